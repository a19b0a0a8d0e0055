# Paper B style (crane reproduce B1, B2): one back-and-forth stroke of the knuckle cylinder,
# slew and main still; the scenario repeats it (50 strokes in make reproduce).
name: reproduce_b
start: {slew: 0.0, main: 1.30, knuckle: 1.75, telescope: 2.0}
points:
  - {slew: 0.0, main: 1.30, knuckle: 1.95}
  - {slew: 0.0, main: 1.30, knuckle: 1.25}
