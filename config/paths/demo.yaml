# A 3-actuator point-to-point path in the style of Paper A: every segment moves slew, main and
# knuckle together; all actuators finish each segment at the same time.
name: demo
points:
  - {slew: 0.0, main: 1.30, knuckle: 1.90}
  - {slew: 0.5, main: 1.45, knuckle: 1.75}
  - {slew: 0.8, main: 1.40, knuckle: 1.60}
  - {slew: 0.2, main: 1.25, knuckle: 1.80}
  - {slew: 0.0, main: 1.30, knuckle: 1.90}
