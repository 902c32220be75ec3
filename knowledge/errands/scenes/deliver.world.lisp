;;; The errands world in world coordinates (metres, heading in degrees,
;;; counter-clockwise positive): the robot at the origin facing +x with nothing on
;;; board, the place D ahead at (3, 0), the package P behind on the left at
;;; (-1, 3).  Seen from the robot, these are deliver.percepts.lisp.  The simulator
;;; counts arrival at P and at D within the radii plus 0.35 (^arrival): 0.1 looser
;;; than the errands motives' 0.25, so that an agent whose noisy sensor (0.05 m)
;;; has confirmed an achievement is there by the world's account too
;;; (docs/semantics.md).  Arriving at P with an empty robot loads the package.

(world
  (robot  ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15 ^cargo 0)
  (object ^id D ^type place   ^x 3  ^y 0 ^radius 0.4 ^arrival 0.35)
  (object ^id P ^type package ^x -1 ^y 3 ^radius 0.4 ^arrival 0.35))
