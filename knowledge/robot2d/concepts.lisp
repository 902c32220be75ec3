;;; Concepts of the paper's two-dimensional robot domain (Table 1a), plus
;;; `approaching`, which the maintenance motive of Table 2 is about.
;;; Percepts are egocentric: an object's ^distance from the robot's centre and
;;; its ^angle in degrees, positive to the left.

(concepts
  ((robot-at ^id (?r ?o) ^distance ?od)
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^distance ?od ^radius ?or))
   :binds    (?d (- ?od (+ ?rr ?or)))
   :veracity (cond ((> ?d 10.0) 0.0)
                   (t (- 1.0 (/ ?d 10.0)))))

  ((robot-facing ^id (?r ?o) ^angle ?a)
   :elements ((robot ^id ?r)
              (object ^id ?o ^angle ?a))
   :veracity (cond ((< ?a 0.0) (- 1.0 (/ ?a -180.0)))
                   ((> ?a 0.0) (- 1.0 (/ ?a 180.0)))
                   ((= ?a 0.0) 1.0)))

  ;; The robot is approaching an obstacle when the gap between their edges is
  ;; small: fully true at contact, not at all beyond a gap of 1.0.
  ((approaching ^id (?r ?o) ^distance ?od)
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^type obstacle ^distance ?od ^radius ?or))
   :binds    (?gap (- ?od (+ ?rr ?or)))
   :veracity (cond ((> ?gap 1.0) 0.0)
                   ((< ?gap 0.0) 1.0)
                   (t (- 1.0 ?gap)))))
