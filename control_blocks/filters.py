"""First-order discrete filters (backward-Euler discretisations) and the adaptive band-pass."""

from __future__ import annotations

import math

from control_blocks.base import Block, positive
from control_blocks.validation import check_sample_time


class HighPass(Block):
    """First-order high-pass, Paper C Eq. 63-64 (time-constant form), Paper F Eq. 59-60.

    y_i = alpha y_{i-1} + alpha (x_i - x_{i-1}),  alpha = Tf / (Tf + Ts) = 1 / (1 + wf Ts).

    Give either ``tf`` (time constant, s) or ``wf`` (corner frequency, rad/s). It is the backward
    Euler form of s / (s + wf): H(z) = alpha (1 - z^-1) / (1 - alpha z^-1). The first sample
    after ``reset()`` is taken as the previous input, so a constant offset (the IMU drift the seed
    removes) gives no start-up spike. State: (y, x_prev).
    """

    inputs = ("x",)
    outputs = ("y",)
    parameters = (positive("tf", optional=True), positive("wf", optional=True))

    def __init__(self, ts: float, *, tf: float | None = None, wf: float | None = None) -> None:
        self.ts = check_sample_time(ts)
        if (tf is None) == (wf is None):
            raise ValueError("HighPass: give exactly one of 'tf' (s) or 'wf' (rad/s)")
        tf_s = self.check("tf", tf) if tf is not None else 1.0 / self.check("wf", wf)
        self.alpha = tf_s / (tf_s + self.ts)
        self.reset()

    def reset(self) -> None:
        self._y = 0.0
        self._x_prev = math.nan

    def get_state(self) -> tuple[float, float]:
        return (self._y, self._x_prev)

    def set_state(self, state: tuple[float, float]) -> None:
        self._y, self._x_prev = state

    def step(self, x: float) -> float:
        if self._x_prev != self._x_prev:  # NaN: first sample after reset
            self._x_prev = x
        self._y = self.alpha * (self._y + x - self._x_prev)
        self._x_prev = x
        return self._y


class LowPass(Block):
    """First-order low-pass, Paper F Eq. 61: y_i = alpha y_{i-1} + (1 - alpha) x_i.

    alpha = 1 / (1 + wf Ts) (Paper F Eq. 59): backward Euler of wf / (s + wf),
    H(z) = (1 - alpha) / (1 - alpha z^-1). Starts from the first input after ``reset()``.
    State: (y,), NaN before the first input.
    """

    inputs = ("x",)
    outputs = ("y",)
    parameters = (positive("wf"),)

    def __init__(self, ts: float, wf: float) -> None:
        self.ts = check_sample_time(ts)
        self.wf = self.check("wf", wf)
        self.alpha = 1.0 / (1.0 + self.wf * self.ts)
        self.reset()

    def reset(self) -> None:
        self._y = math.nan

    def get_state(self) -> tuple[float]:
        return (self._y,)

    def set_state(self, state: tuple[float]) -> None:
        (self._y,) = state

    def step(self, x: float) -> float:
        if self._y != self._y:
            self._y = x
        self._y = self.alpha * self._y + (1.0 - self.alpha) * x
        return self._y


class AdaptiveBandPass(Block):
    """Critically damped band-pass with a centre frequency that may change every tick.

    Paper F Eq. 55-62: G_BP(s) = 2 s wf / (s^2 + 2 s wf + wf^2) = 2 (wf/(s+wf)) (s/(s+wf)),
    implemented as a high-pass followed by a low-pass sharing alpha = 1 / (1 + wf Ts):
      y_HP,i = alpha y_HP,i-1 + alpha (x_i - x_i-1)          (Eq. 60)
      y_LP,i = alpha y_LP,i-1 + (1 - alpha) y_HP,i           (Eq. 61)
      y_BP,i = 2 y_LP,i                                      (Eq. 62)
    ``step(x, wf)`` takes the centre frequency of this tick (Eq. 58: wf = w_tip(xt)), a port
    like any other. The gain at wf is 1 and the phase 0 there (continuous form).
    State: (y_HP, y_LP, x_prev).
    """

    inputs = ("x", "wf")
    outputs = ("y",)
    parameters = (positive("wf_min"), positive("wf_max"))

    def __init__(self, ts: float, wf_min: float = 0.1, wf_max: float = 1000.0) -> None:
        self.ts = check_sample_time(ts)
        self.wf_min = self.check("wf_min", wf_min)
        self.wf_max = self.check("wf_max", wf_max)
        if self.wf_max <= self.wf_min:
            raise ValueError("AdaptiveBandPass: 'wf_max' must be greater than 'wf_min'")
        self.reset()

    def reset(self) -> None:
        self._hp = 0.0
        self._lp = 0.0
        self._x_prev = math.nan

    def get_state(self) -> tuple[float, float, float]:
        return (self._hp, self._lp, self._x_prev)

    def set_state(self, state: tuple[float, float, float]) -> None:
        self._hp, self._lp, self._x_prev = state

    def step(self, x: float, wf: float) -> float:
        # Clamp rather than raise: wf comes from a signal (the telescope length estimate).
        if wf < self.wf_min:
            wf = self.wf_min
        elif wf > self.wf_max:
            wf = self.wf_max
        alpha = 1.0 / (1.0 + wf * self.ts)
        if self._x_prev != self._x_prev:
            self._x_prev = x
        self._hp = alpha * (self._hp + x - self._x_prev)
        self._x_prev = x
        self._lp = alpha * self._lp + (1.0 - alpha) * self._hp
        return 2.0 * self._lp
