;;; A room warmed by a heater that takes time to warm up, while heat leaks out of the window:
;;; proportional control settles short of the setpoint, and the integral of the mismatch makes
;;; up the difference (docs/language.md, "PID skills").  Nothing in it moves.

(controls
  (heater ^power (0 2)))

(concepts
  ;; A room is warm to the degree its temperature nears the setpoint.
  ((warm ^id ?r ^temperature ?t)
   :elements ((room ^id ?r ^temperature ?t ^setpoint ?s))
   :binds    (?gap (- ?s ?t))
   :veracity (cond ((<= ?gap 0.0) 1.0)
                   ((>= ?gap 5.0) 0.0)
                   (t (- 1.0 (/ ?gap 5.0))))))

(motives
  ;; every cycle away from the setpoint costs in proportion to the gap
  ((warm ^id ?r)
   :conditions ((room ^id ?r ^temperature ?t ^setpoint ?s))
   :utility    (* -0.1 (abs (- ?s ?t)))
   :type       maintenance)

  ;; settled: within 0.05 of the setpoint pays once
  ((warm ^id ?r)
   :conditions ((room ^id ?r ^temperature ?t ^setpoint ?s))
   :utility    (cond ((< (abs (- ?s ?t)) 0.05) 5.0) (t 0.0))
   :type       achievement))

(skills
  ;; proportional: power from the mismatch alone
  ((heat ?h ?r)
   :elements ((heater ^id ?h ^room ?r)
              (room ^id ?r))
   :control  ((heater ^id ?h ^power (* 2.0 $mismatch)))
   :target   ((warm ^id ?r)))

  ;; proportional and integral: the mismatch summed over the intention's cycles, at most 20
  ((heat-pi ?h ?r)
   :elements ((heater ^id ?h ^room ?r)
              (room ^id ?r))
   :control  ((heater ^id ?h ^power (+ (* 2.0 $mismatch) (* 0.02 $mismatch-integral))))
   :target   ((warm ^id ?r))
   :integral-limit 20)

  ;; and the rate: a falling mismatch (the room warming) holds the power back
  ((heat-pid ?h ?r)
   :elements ((heater ^id ?h ^room ?r)
              (room ^id ?r))
   :control  ((heater ^id ?h ^power (+ (* 2.0 $mismatch) (* 0.02 $mismatch-integral)
                                       (* 2.0 $mismatch-rate))))
   :target   ((warm ^id ?r))
   :integral-limit 20))

(processes
  ;; the heater's output follows its power with a lag: a quarter of the difference per cycle
  ((warming-up ?h)
   :elements ((heater ^id ?h ^power ?p ^output ?o))
   :changes  ((heater ^id ?h ^output (* 0.25 (- ?p ?o)))))

  ((heating ?h ?r)
   :elements ((heater ^id ?h ^room ?r ^output ?o)
              (room ^id ?r ^temperature ?t))
   :changes  ((room ^id ?r ^temperature (* 0.5 ?o))))

  ((leaking ?w ?r)
   :elements ((window ^id ?w ^room ?r ^open ?o)
              (room ^id ?r ^temperature ?t ^outside ?out))
   :tests    ((> ?t ?out))
   :changes  ((room ^id ?r ^temperature (* -0.02 ?o (- ?t ?out))))))
