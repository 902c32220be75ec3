;;; Berth: a wider berth past obstacles, for a planner that samples.
;;;
;;; Load together with knowledge/robot2d (its concepts, motives, skills and
;;; processes).  robot2d's avoidance skills keep one margin, 0.3 beyond the
;;; radii (avoidance.lisp), and the plan they make for Figure 1 passes O1 and
;;; O2 0.17 and 0.22 clear: safe as long as the robot moves as it predicts, so a
;;; deterministic planner sees no risk in it.  This file adds two things.
;;;
;;; `drift`, a process: as the robot moves, where each object is relative to it
;;; drifts, by an error of standard deviation 0.2 times the distance moved that
;;; cycle, the same in every direction (0.2 x ?m on the distance and 0.2 x ?m /
;;; ?d radians on the angle: an isotropic error seen from the robot).  It adds
;;; to move-relative's change (processes add up); with nominal draws it adds 0.
;;;
;;; `berth-on-left` and `berth-on-right`, skills: the avoidance skills with a
;;; margin of 0.6, which *widen* a swerve and never start one: they apply only
;;; while the robot already turns their way (its ^turn-rate, the control it
;;; executes, beyond 0.5 degrees a cycle).  Alone they never apply to an
;;; obstacle dead ahead, so they remove no collision; added to a swerve they
;;; keep it going until the obstacle is seen 0.6 clear of the way ahead (the
;;; path then passes it about 0.35 clear).
;;;
;;; So a deterministic planner (`pug plan --samples 0`: nominal draws, no drift)
;;; finds Figure 1's plan, which leaves nothing to repair, and never takes a
;;; berth skill.  A planner that samples (`--samples 16`) sees near misses in
;;; some samples of that plan (in 4 of 16, the robot comes within 0.1 of O1);
;;; robot2d's motives against approaching make them negative utility, repairs
;;; are retrieved for it, and a berth skill removes it from every sample (then
;;; one for O2, which the wider swerve round O1 passes closer): the planner
;;; takes the wider berth by itself, at the price of a few more steps
;;; (docs/planning.md, "A wider berth under noise").

(concepts
  ;; clear-on-left and clear-on-right (avoidance.lisp) with a margin of 0.6
  ((wide-clear-on-left ^id (?r ?o))
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^type obstacle ^distance ?d ^angle ?a ^radius ?or))
   :binds    (?need (min 90.0 (* 57.2958 (/ (+ ?rr ?or 0.6) ?d))))
   :veracity (cond ((<= ?a (- ?need)) 1.0)
                   ((>= ?a 0.0) 0.0)
                   (t (/ (- ?a) ?need))))

  ((wide-clear-on-right ^id (?r ?o))
   :elements ((robot ^id ?r ^radius ?rr)
              (object ^id ?o ^type obstacle ^distance ?d ^angle ?a ^radius ?or))
   :binds    (?need (min 90.0 (* 57.2958 (/ (+ ?rr ?or 0.6) ?d))))
   :veracity (cond ((>= ?a ?need) 1.0)
                   ((<= ?a 0.0) 0.0)
                   (t (/ ?a ?need)))))

(skills
  ;; While turning left past an obstacle on the right, go on turning left
  ;; until it is clear by the wider margin.
  ((berth-on-left ?r ?o)
   :elements ((robot ^id ?r ^turn-rate ?tr)
              (object ^id ?o ^type obstacle ^angle ?a ^distance ?d))
   :tests    ((> ?tr 0.5) (< ?a 0.0) (> ?a -90.0) (< ?d 2.5))
   :control  ((robot ^id ?r ^turn-rate (* 30.0 $mismatch (min 1.0 (/ 1.5 ?d)))))
   :target   ((wide-clear-on-left ^id (?r ?o))))

  ((berth-on-right ?r ?o)
   :elements ((robot ^id ?r ^turn-rate ?tr)
              (object ^id ?o ^type obstacle ^angle ?a ^distance ?d))
   :tests    ((< ?tr -0.5) (> ?a 0.0) (< ?a 90.0) (< ?d 2.5))
   :control  ((robot ^id ?r ^turn-rate (* -30.0 $mismatch (min 1.0 (/ 1.5 ?d)))))
   :target   ((wide-clear-on-right ^id (?r ?o)))))

(processes
  ((drift ?r ?o)
   :elements ((robot ^id ?r ^move-rate ?m)
              (object ^id ?o ^distance ?d))
   :changes  ((object ^id ?o ^distance (* ?m (normal 0.0 0.2))
                             ^angle    (* 57.2958 (/ ?m ?d) (normal 0.0 0.2))))))
