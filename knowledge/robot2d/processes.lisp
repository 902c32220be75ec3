;;; Processes of the robot domain (Table 4): how moving and turning change
;;; what the robot perceives.  Changes are per cycle.

(processes
  ((move-relative ?r ?o)
   :elements ((robot ^id ?r ^move-rate ?m)
              (object ^id ?o ^distance ?d ^angle ?a))
   :changes  ((object ^id ?o ^distance (*dd ?d ?a ?m)
                             ^angle    (*da ?d ?a ?m))))

  ((turn-relative ?r ?o)
   :elements ((robot ^id ?r ^turn-rate ?t)
              (object ^id ?o ^angle ?a))
   :changes  ((object ^id ?o ^angle (- ?t)))))
