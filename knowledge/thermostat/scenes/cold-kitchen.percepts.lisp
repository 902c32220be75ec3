(room   ^id kitchen ^temperature 18.0 ^setpoint 20.0 ^humidity 0.4 ^outside 5.0)
(heater ^id H1 ^room kitchen ^power 0.0)
(window ^id W1 ^room kitchen ^open 0.5)
