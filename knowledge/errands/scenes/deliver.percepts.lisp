;;; The robot at the origin facing +x; the place D ahead at (3, 0), the package
;;; P behind on the left at (-1, 3).  D is nearer and in view, but worth
;;; nothing until P is on board.
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0 ^cargo 0.0)
(object ^id D ^type place   ^distance 3.0   ^angle 0.0     ^radius 0.4)
(object ^id P ^type package ^distance 3.1623 ^angle 108.435 ^radius 0.4)
