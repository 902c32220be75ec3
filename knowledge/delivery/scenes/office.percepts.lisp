;;; The delivery world (office.world.lisp) seen from the robot: the door S on its
;;; left, the package P behind it on the left, the place D almost ahead.
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0 ^cargo 0.0)
(object ^id S ^type door    ^distance 1.5    ^angle 90.0    ^radius 0.2)
(object ^id P ^type package ^distance 2.6926 ^angle 111.801 ^radius 0.3)
(object ^id D ^type place   ^distance 2.0224 ^angle 8.5308  ^radius 0.4)
