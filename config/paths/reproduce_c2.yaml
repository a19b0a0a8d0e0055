# Like Paper E Fig. 14 (crane reproduce C2, and the start of the random survey paths): long
# constant-velocity segments, the slew and the booms moving in turn, about 105 s; the knuckle
# kept at or below 1.80 m as in reproduce_c1.
name: reproduce_c2
start: {slew: 0.0, main: 1.30, knuckle: 1.75, telescope: 2.0}
points:
  - {slew: 1.5, main: 1.30, knuckle: 1.75}
  - {slew: 1.5, main: 1.60, knuckle: 1.55}
  - {slew: -1.0, main: 1.60, knuckle: 1.55}
  - {slew: -1.0, main: 1.35, knuckle: 1.80}
  - {slew: 0.0, main: 1.30, knuckle: 1.75}
