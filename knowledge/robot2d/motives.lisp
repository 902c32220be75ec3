;;; Motives of the robot domain (Table 2).

(motives
  ;; Reaching the target pays once.
  ((robot-at ^id (?r ?o))
   :conditions ((robot ^id ?r ^radius ?rr)
                (object ^id ?o ^type target ^distance ?od ^radius ?or))
   :utility    (cond ((< ?od (+ ?rr ?or 0.25)) 10.0) (t 0.0))
   :type       achievement)

  ;; Overlapping an obstacle costs on every cycle it lasts.
  ((approaching ^id (?r ?o))
   :conditions ((robot ^id ?r ^radius ?rr)
                (object ^id ?o ^type obstacle ^distance ?od ^radius ?or))
   :utility    (cond ((< ?od (+ ?rr ?or)) -20.0) (t 0.0))
   :type       maintenance))
