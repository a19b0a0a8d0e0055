# A 3-actuator point-to-point path in the style of Paper A: every segment moves slew, main and
# knuckle together and all three finish each segment at the same time. Each actuator limits at
# least one segment (main out-stroke in the first, knuckle out-stroke in the second, slew in
# the third and fourth), so every valve signal reaches its u_threshold level once.
name: demo
# where crane sim and the tests put the crane at rest first (a real crane starts where it is)
start: {slew: 0.0, main: 1.30, knuckle: 1.90, telescope: 2.0}
points:
  - {slew: 0.3, main: 1.60, knuckle: 1.60}
  - {slew: 0.8, main: 1.55, knuckle: 1.95}
  - {slew: -0.2, main: 1.40, knuckle: 1.80}
  - {slew: 0.0, main: 1.30, knuckle: 1.90}
