;;; The delivery world in world coordinates (metres, heading in degrees,
;;; counter-clockwise positive): the robot at the origin facing +x with nothing
;;; on board; the door S of a store room on its left at (0, 1.5), the package P in
;;; the room at (-1, 2.5), the place D in the hall ahead at (2, 0.3).  D is the
;;; nearest and in view, but worth nothing until P is on board, and P is reached
;;; through S.  The simulator counts arrival within the radii plus 0.35, 0.1 looser
;;; than the knowledge's 0.25 (as knowledge/errands does); arriving at P with an
;;; empty robot loads the package.  Seen from the robot: office.percepts.lisp.

(world
  (robot  ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15 ^cargo 0)
  (object ^id S ^type door    ^x 0  ^y 1.5 ^radius 0.2 ^arrival 0.35)
  (object ^id P ^type package ^x -1 ^y 2.5 ^radius 0.3 ^arrival 0.35)
  (object ^id D ^type place   ^x 2  ^y 0.3 ^radius 0.4 ^arrival 0.35))
