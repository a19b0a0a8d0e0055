# Paper F style (crane reproduce F1): the telescope retracts and the tip lifts, main and
# knuckle moving with it, slew still: the path of Paper F sec. 6, [x_m, x_k, x_t] from
# [1.38, 1.8, 4.0] m to [1.43, 1.85, 2.0] m (the laboratory ran a similar one, sec. 7).
name: reproduce_f1
start: {slew: 0.0, main: 1.38, knuckle: 1.80, telescope: 4.0}
points:
  - {slew: 0.0, main: 1.43, knuckle: 1.85, telescope: 2.0}
