;;; The world of the paper's Figure 1, in world coordinates (metres, heading in
;;; degrees, counter-clockwise positive).  The robot starts at the origin facing
;;; the target O3 along +x; obstacles O1 and O2 lie across its path.  Seen from
;;; the robot, these are the percepts of Table 1(b) (table1.percepts.lisp).
;;; The simulator counts arrival at O3 within the radii plus 0.35 (^arrival): 0.1
;;; looser than the achievement motive's 0.25 (motives.lisp), so that an agent
;;; whose noisy sensor (0.05 m) has confirmed its achievement is there by the
;;; world's account too (docs/semantics.md, "Achievements, live").
;;; The robot drives at most 0.2 a cycle either way (4 m/s at the agent's
;;; 20 Hz) and turns at most 6 degrees a cycle (120 degrees/s): the simulator
;;; clamps whatever it is sent into these.  The robot2d knowledge declares the
;;; same limits, forward driving only (skills.lisp).

(world
  (robot  ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15)
  (limits ^move-rate (-0.2 0.2) ^turn-rate (-6 6))
  (object ^id O1 ^type obstacle ^x 2 ^y 0 ^radius 0.4)
  (object ^id O2 ^type obstacle ^x 4 ^y 1 ^radius 0.4)
  (object ^id O3 ^type target   ^x 6 ^y 0 ^radius 0.4 ^arrival 0.35))
