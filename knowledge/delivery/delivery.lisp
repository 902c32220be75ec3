;;; Delivery: fetch a package from a room and bring it to a place, written with
;;; composite skills (docs/language.md, "Composite skills").
;;;
;;; Load together with knowledge/robot2d (its concepts, controls and processes).  The package P is in a room whose door S the robot must go
;;; through; the place D is in the hall.  Delivering pays 20, once, when the
;;; robot reaches D with the package on board.  The skills say how it is done:
;;;
;;;   deliver  = fetch, then go to the place            (a sequence)
;;;   fetch    = go to the room's door, then to the package  (a sequence)
;;;   go-to    = turn toward it and head for it         (in parallel)
;;;
;;; so the planners need not find the order, and a failure is reported with its
;;; place in it, such as "(deliver R1 P S D) > 1 (fetch R1 P S) > 2 (go-to R1 P)
;;; > 2 (head-for R1 P)".  Once it has reached the package with nothing on board,
;;; the robot loads it (`pick-up`, as the simulator does on arrival).

(concepts
  ;; Within reach: fully true once the gap between their edges is under 0.25.
  ((reached ^id (?r ?o))
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^distance ?od ^radius ?or))
   :binds    (?gap (- ?od (+ ?rr ?or)))
   :veracity (cond ((< ?gap 0.25) 1.0)
                   ((> ?gap 10.25) 0.0)
                   (t (- 1.0 (/ (- ?gap 0.25) 10.0)))))

  ;; The package is on board.
  ((holding ^id (?r ?p))
   :elements ((robot ^id ?r ^cargo ?c)
              (object ^id ?p ^type package))
   :veracity (cond ((> ?c 0.5) 1.0) (t 0.0)))

  ;; The package, fetched from the room behind door ?s, is at the place: graded
  ;; by the distance to the place while it is on board, 0 without it.
  ((delivered ^id (?r ?p ?s ?q))
   :elements ((robot ^id ?r ^radius ?rr ^cargo ?c)
              (object ^id ?p ^type package)
              (object ^id ?s ^type door)
              (object ^id ?q ^type place ^distance ?qd ^radius ?qr))
   :binds    (?gap (- ?qd (+ ?rr ?qr)))
   :veracity (cond ((< ?c 0.5) 0.0)
                   ((< ?gap 0.25) 1.0)
                   ((> ?gap 10.25) 0.0)
                   (t (- 1.0 (/ (- ?gap 0.25) 10.0))))))

(motives
  ;; Delivering pays once, with the package on board at the place.
  ((delivered ^id (?r ?p ?s ?q))
   :conditions ((robot ^id ?r ^radius ?rr ^cargo ?c)
                (object ^id ?p ^type package)
                (object ^id ?s ^type door)
                (object ^id ?q ^type place ^distance ?qd ^radius ?qr))
   :utility    (cond ((and (< ?qd (+ ?rr ?qr 0.25)) (> ?c 0.5)) 20.0) (t 0.0))
   :type       achievement))

(skills
  ;; Turn toward an object, quickly: up to the robot's limit of 6 degrees a
  ;; cycle (robot2d's turn-to turns 5 degrees a cycle at most, and slows down
  ;; all the way).
  ((face ?r ?o)
   :elements ((robot ^id ?r)
              (object ^id ?o ^angle ?a))
   :control  ((robot ^id ?r ^turn-rate (* 30.0 (sign ?a) $mismatch)))
   :target   ((robot-facing ^id (?r ?o))))

  ;; Drive toward an object roughly ahead until within reach.  robot2d's move-to
  ;; slows down all the way (its target is graded over 10 m); this one keeps a
  ;; crawl of 0.02 a cycle until the gap is under 0.25, where its target is fully
  ;; true and it stops.
  ((head-for ?r ?o)
   :elements ((robot ^id ?r)
              (object ^id ?o ^angle ?a))
   :tests    ((> ?a -45) (< ?a 45))
   :control  ((robot ^id ?r ^move-rate (cond ((> $mismatch 0.0) (+ 0.02 (* 2.0 $mismatch)))
                                             (t 0.0))))
   :target   ((reached ^id (?r ?o))))

  ((go-to ?r ?o)
   :parallel ((face ?r ?o) (head-for ?r ?o))
   :target   ((reached ^id (?r ?o))))

  ((fetch ?r ?p ?s)
   :sequence ((go-to ?r ?s) (go-to ?r ?p))
   :target   ((holding ^id (?r ?p))))

  ((deliver ?r ?p ?s ?q)
   :sequence ((fetch ?r ?p ?s) (go-to ?r ?q))
   :target   ((delivered ^id (?r ?p ?s ?q)))))

(processes
  ;; Once it has reached a package (within reach), with nothing on board, the
  ;; robot loads it.
  ((pick-up ?r ?p)
   :elements ((robot ^id ?r ^cargo ?c)
              (object ^id ?p ^type package)
              (reached ^id (?r ?p) ^veracity ?v))
   :tests    ((>= ?v 1.0) (< ?c 0.5))
   :changes  ((robot ^id ?r ^cargo 1.0))))
