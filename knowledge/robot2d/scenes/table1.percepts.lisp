;;; The percepts of Table 1(b): the robot, obstacles O1 and O2, target O3.
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)
(object ^id O1 ^type obstacle ^distance 2.0   ^angle 0.0    ^radius 0.4)
(object ^id O2 ^type obstacle ^distance 4.123 ^angle 14.032 ^radius 0.4)
(object ^id O3 ^type target   ^distance 6.0   ^angle 0.0    ^radius 0.4)
