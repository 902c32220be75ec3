;;; Errands: fetch a package, then deliver it to a place.
;;;
;;; Load together with knowledge/robot2d (its concepts, skills and processes).
;;; Reaching the package pays 5 and loads it (the robot's ^cargo becomes 1);
;;; reaching the place pays 20, but only with the package on board.  Going to
;;; the place first pays nothing and leaves the delivery still to do, so the
;;; order of the two sub-goals matters: a task planner's job.

(motives
  ;; Picking the package up pays once.
  ((robot-at ^id (?r ?p))
   :conditions ((robot ^id ?r ^radius ?rr)
                (object ^id ?p ^type package ^distance ?d ^radius ?pr))
   :utility    (cond ((< ?d (+ ?rr ?pr 0.25)) 5.0) (t 0.0))
   :type       achievement)

  ;; Delivering pays once, with cargo on board.
  ((robot-at ^id (?r ?q))
   :conditions ((robot ^id ?r ^radius ?rr ^cargo ?c)
                (object ^id ?q ^type place ^distance ?d ^radius ?qr))
   :utility    (cond ((and (< ?d (+ ?rr ?qr 0.25)) (> ?c 0.5)) 20.0) (t 0.0))
   :type       achievement))

(processes
  ;; Within reach of a package with nothing on board, the robot loads it.
  ((pick-up ?r ?p)
   :elements ((robot ^id ?r ^radius ?rr ^cargo ?c)
              (object ^id ?p ^type package ^distance ?d ^radius ?pr))
   :tests    ((< ?d (+ ?rr ?pr 0.25)) (< ?c 0.5))
   :changes  ((robot ^id ?r ^cargo 1.0))))
