;;; Skills of the robot domain (Table 3a) and the control attributes they set.

(controls
  (robot ^move-rate ^turn-rate))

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
