;;; A second domain, of rooms, heaters and windows: nothing in it moves.
;;; It exercises all four kinds of element, concepts over concepts, :tests,
;;; :binds, constants in elements and a percept shared by two entities.

(controls
  (heater ^power))

(concepts
  ;; A room is warm to the degree its temperature nears the setpoint.
  ((warm ^id ?r ^temperature ?t)
   :elements ((room ^id ?r ^temperature ?t ^setpoint ?s))
   :binds    (?gap (- ?s ?t))
   :veracity (cond ((<= ?gap 0.0) 1.0)
                   ((>= ?gap 5.0) 0.0)
                   (t (- 1.0 (/ ?gap 5.0)))))

  ;; An open window in a room lets heat out.
  ((draughty ^id ?r)
   :elements ((window ^id ?w ^room ?r ^open ?o)
              (room ^id ?r))
   :tests    ((> ?o 0.0))
   :veracity ?o)

  ;; Comfortable: warm and not draughty (a concept over concepts).
  ((comfortable ^id ?r)
   :elements ((warm ^id ?r ^veracity ?v)
              (room ^id ?r ^humidity ?h))
   :tests    ((< ?h 0.7))
   :veracity (min ?v (- 1.0 ?h))))

(motives
  ((comfortable ^id ?r)
   :conditions ((room ^id ?r ^temperature ?t ^setpoint ?s))
   :utility    (cond ((>= ?t ?s) 5.0) (t 0.0))
   :type       achievement)

  ((draughty ^id ?r)
   :conditions ((window ^id ?w ^room ?r ^open ?o))
   :utility    (* -1.0 ?o)
   :type       maintenance))

(skills
  ((heat ?h ?r)
   :elements ((heater ^id ?h ^room ?r)
              (room ^id ?r))
   :control  ((heater ^id ?h ^power (* 2.0 $mismatch)))
   :target   ((warm ^id ?r))))

(processes
  ((heating ?h ?r)
   :elements ((heater ^id ?h ^room ?r ^power ?p)
              (room ^id ?r ^temperature ?t))
   :changes  ((room ^id ?r ^temperature (* 0.5 ?p))))

  ((leaking ?w ?r)
   :elements ((window ^id ?w ^room ?r ^open ?o)
              (room ^id ?r ^temperature ?t ^outside ?out))
   :tests    ((> ?t ?out))
   :changes  ((room ^id ?r ^temperature (* -0.02 ?o (- ?t ?out))))))
