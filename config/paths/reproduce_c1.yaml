# Paper C style (crane reproduce C1): main and knuckle, slew still; the kicked-payload runs
# hold the start pose. Anti-swing paths keep the knuckle cylinder at or below 1.80 m: near
# 1.95 m the knuckle boom stretches out in line with the main boom (a singularity of the
# Jacobian), where radial tip motion needs unbounded cylinder rates.
name: reproduce_c1
start: {slew: 0.0, main: 1.30, knuckle: 1.75, telescope: 2.0}
points:
  - {slew: 0.0, main: 1.55, knuckle: 1.50}
  - {slew: 0.0, main: 1.35, knuckle: 1.80}
  - {slew: 0.0, main: 1.55, knuckle: 1.50}
  - {slew: 0.0, main: 1.30, knuckle: 1.75}
