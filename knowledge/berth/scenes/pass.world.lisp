;;; A pass: one obstacle beside the way to the target, so near it that driving
;;; straight leaves 0.15 between the robot and the obstacle (knowledge/berth):
;;; clear of the near-miss band (0.1, robot2d's motives.lisp) with no swerve at
;;; all, which is what a deterministic planner does; a planner that samples the
;;; drift swerves round it.  Seen from the robot: pass.percepts.lisp.  Arrival
;;; as in Figure 1's world (robot2d's figure1.world.lisp).

(world
  (robot  ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15)
  (limits ^move-rate (-0.2 0.2) ^turn-rate (-6 6))
  (object ^id O1 ^type obstacle ^x 3 ^y 0.7 ^radius 0.4)
  (object ^id O3 ^type target   ^x 6 ^y 0 ^radius 0.4 ^arrival 0.35))
