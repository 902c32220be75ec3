;;; Skills of the robot domain (Table 3a) and the control attributes they set,
;;; with their limits (per agent cycle of 20 Hz, docs/semantics.md): a turn of
;;; at most 6 degrees a cycle (120 degrees/s, what a small wheeled robot such as
;;; a TurtleBot3 turns at; unlimited, the first control after Figure 1's plan
;;; asked for 22.5, 450 degrees/s), and forward driving only, at most 0.2 a
;;; cycle (4 m/s).  That is fast for a small robot, but the paper's move-to
;;; drives Figure 1's robot off at 0.1635 a cycle (and Table 3's example at
;;; 0.145): a lower limit would change the paper's numbers.  The agent sends,
;;; and plans with, the intentions' summed controls held within these.

(controls
  (robot ^move-rate (0 0.2) ^turn-rate (-6 6)))

(skills
  ((move-to ?r ?o)
   :elements ((robot ^id ?r ^turn-rate ?t)
              (object ^id ?o ^angle ?a))
   :tests    ((> ?a -90) (< ?a 90))
   :control  ((robot ^id ?r ^move-rate (* 0.3 $mismatch)))
   :target   ((robot-at ^id (?r ?o))))

  ((turn-to ?r ?o)
   :elements ((robot ^id ?r)
              (object ^id ?o ^angle ?a))
   :control  ((robot ^id ?r ^turn-rate (* 5.0 (sign ?a) $mismatch)))
   :target   ((robot-facing ^id (?r ?o)))))
