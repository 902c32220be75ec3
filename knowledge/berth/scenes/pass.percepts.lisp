;;; The pass of pass.world.lisp seen from the robot: obstacle O1 3.08 ahead,
;;; 13.1 degrees to the left; target O3 6 ahead.
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)
(object ^id O1 ^type obstacle ^distance 3.0805844 ^angle 13.134022 ^radius 0.4)
(object ^id O3 ^type target   ^distance 6.0       ^angle 0.0       ^radius 0.4)
