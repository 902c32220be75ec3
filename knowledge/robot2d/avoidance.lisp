;;; Avoiding obstacles (the paper's avoid-on-left and avoid-on-right).
;;;
;;; To pass an obstacle on its left, the robot keeps the obstacle far enough to
;;; its right that, driving straight on, it would clear it: the obstacle's angle
;;; must be at most -?need degrees, where ?need is the angle under which the
;;; combined radii plus a margin of 0.3 are seen at the obstacle's distance
;;; (small-angle estimate, capped at 90).  Veracity grows linearly from 0 with
;;; the obstacle dead ahead to 1 at -?need.  `clear-on-right` is the mirror.
;;;
;;; Each skill applies only while the obstacle is ahead and nearer than 2.5, and
;;; on the side of the way to the target it passes the obstacle on: avoid-on-left
;;; while the obstacle is right of the target's direction (or on it), so the
;;; robot goes round it on the target's side; avoid-on-right while it is left of
;;; it.  An obstacle exactly on the way to the target is passed on its left, so
;;; the two never compete for it there (docs/semantics.md).  Comparing with the
;;; target's direction rather than the heading keeps the side once the robot has
;;; turned: with the turn rate limited (skills.lisp), Figure 1's swerve round O1
;;; leaves O2 right of the heading but still left of the way to O3.  Each skill
;;; also applies while the obstacle is more than 10 degrees to the side it keeps
;;; it on, whatever the target: an obstacle nearly on the way to the target
;;; (Figure 1's O1) is then not dropped, once the swerve has begun, by a noisy
;;; reading that puts it a degree on the other side of the target's direction.
;;;
;;; An obstacle that *blocks the way* (within 10 degrees of the heading and 14
;;; of the way to the target) is passed on its left while the robot is not
;;; already swerving right (turning right by more than 1 degree a cycle): the
;;; rule for an obstacle exactly on the way, widened, because a sensor's noise
;;; (3 degrees on each of the two angles compared) puts such an obstacle on
;;; either side of the way from one reading to the next.  Without it, Figure 1's
;;; O1, exactly on the way to O3, was passed on its left only on the readings
;;; that put it right of O3; in 12 of 200 seeded noisy runs the robot drove at
;;; O1 for the 4 cycles or more that make a swerve at 6 degrees a cycle too late,
;;; and touched it (none of 200 now).  The robot's own turn rate (a percept: the control it is executing) is
;;; what keeps a swerve to the right that has begun (round an obstacle the plan
;;; passes on its right, as Figure 1's O2) when the obstacle comes into the band.
;;; The turn rate grows with the mismatch and, within 1.5, with nearness, so the
;;; nearest obstacle wins when two pull opposite ways.

(concepts
  ((clear-on-left ^id (?r ?o))
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^type obstacle ^distance ?d ^angle ?a ^radius ?or))
   :binds    (?need (min 90.0 (* 57.2958 (/ (+ ?rr ?or 0.3) ?d))))
   :veracity (cond ((<= ?a (- ?need)) 1.0)
                   ((>= ?a 0.0) 0.0)
                   (t (/ (- ?a) ?need))))

  ((clear-on-right ^id (?r ?o))
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^type obstacle ^distance ?d ^angle ?a ^radius ?or))
   :binds    (?need (min 90.0 (* 57.2958 (/ (+ ?rr ?or 0.3) ?d))))
   :veracity (cond ((>= ?a ?need) 1.0)
                   ((<= ?a 0.0) 0.0)
                   (t (/ ?a ?need)))))

(skills
  ;; Turn left (positive turn-rate) until the obstacle is clear on the right.
  ((avoid-on-left ?r ?o)
   :elements ((robot ^id ?r ^turn-rate ?tr)
              (object ^id ?o ^type obstacle ^angle ?a ^distance ?d)
              (object ^id ?t ^type target ^angle ?ta))
   :tests    ((or (<= ?a ?ta)
                  (<= ?a -10.0)
                  (and (< (abs ?a) 10.0) (< (abs (- ?a ?ta)) 14.0) (>= ?tr -1.0)))  ; blocking
              (> ?a -90.0) (< ?d 2.5))
   :control  ((robot ^id ?r ^turn-rate (* 30.0 $mismatch (min 1.0 (/ 1.5 ?d)))))
   :target   ((clear-on-left ^id (?r ?o))))

  ((avoid-on-right ?r ?o)
   :elements ((robot ^id ?r ^turn-rate ?tr)
              (object ^id ?o ^type obstacle ^angle ?a ^distance ?d)
              (object ^id ?t ^type target ^angle ?ta))
   :tests    ((or (> ?a ?ta) (> ?a 10.0))
              (or (>= (abs ?a) 10.0) (>= (abs (- ?a ?ta)) 14.0) (< ?tr -1.0))  ; not blocking
              (< ?a 90.0) (< ?d 2.5))
   :control  ((robot ^id ?r ^turn-rate (* -30.0 $mismatch (min 1.0 (/ 1.5 ?d)))))
   :target   ((clear-on-right ^id (?r ?o)))))
