(room   ^id lounge ^temperature 16.0 ^setpoint 20.0 ^outside 5.0)
(heater ^id H1 ^room lounge ^power 0.0 ^output 0.0)
(window ^id W1 ^room lounge ^open 0.5)
