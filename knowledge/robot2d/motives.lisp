;;; Motives of the robot domain (Table 2), and a near-miss motive of our own.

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
   :type       maintenance)

  ;; A near miss, a gap from 0 to 0.1 between robot and obstacle, costs a little
  ;; on every cycle it lasts: the safety margin plans keep.  It rates the same
  ;; `approaching` instance as the overlap motive above (their utilities add),
  ;; so a plan that grazes an obstacle is repaired as one that hits it is; an
  ;; overlap still costs exactly the -20 above, and a plan that keeps 0.1 clear
  ;; is rated as before.
  ((approaching ^id (?r ?o))
   :conditions ((robot ^id ?r ^radius ?rr)
                (object ^id ?o ^type obstacle ^distance ?od ^radius ?or))
   :utility    (cond ((< ?od (+ ?rr ?or)) 0.0)
                     ((< ?od (+ ?rr ?or 0.1)) -1.0)
                     (t 0.0))
   :type       maintenance))
