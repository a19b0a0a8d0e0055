"""Position feedback with direction-dependent velocity feedforward."""

from __future__ import annotations

from control_blocks.base import Block, Param

_GAIN = (0.0, 1e4)


class PositionFeedforward(Block):
    """u = v_ref k_ff + (x_ref - x) k_p, saturated to [-1, 1]: Eq. 3.14 (Paper A Eq. 29).

    k_ff is ``kff_out`` when v_ref > 0 (out-stroke) and ``kff_in`` otherwise, the theoretical
    values being A/Qmax for each chamber (Paper C Table 5). The gains are plain attributes so a
    validated parameter change can replace them at a tick boundary. Stateless.
    """

    inputs = ("x_ref", "v_ref", "x")
    outputs = ("u",)
    parameters = (
        Param("kp", *_GAIN, tunable=True),
        Param("kff_out", *_GAIN, tunable=True),
        Param("kff_in", *_GAIN, tunable=True),
        Param("u_max", 0.0, 1.0, lo_open=True, tunable=True),
    )

    def __init__(self, kp: float, kff_out: float, kff_in: float, u_max: float = 1.0) -> None:
        self.kp = self.check("kp", kp)
        self.kff_out = self.check("kff_out", kff_out)
        self.kff_in = self.check("kff_in", kff_in)
        self.u_max = self.check("u_max", u_max)

    def step(self, x_ref: float, v_ref: float, x: float) -> float:
        kff = self.kff_out if v_ref > 0.0 else self.kff_in
        u = v_ref * kff + (x_ref - x) * self.kp
        if u > self.u_max:
            return self.u_max
        if u < -self.u_max:
            return -self.u_max
        return u


class PositionFeedback(Block):
    """The feedback term of Eq. 3.22: e = x_ref - x and u = kp e (outputs ``u`` and ``e``).

    Used where the feedforward is a block of its own (the adaptive feedforward, Paper B).
    Stateless (its output list is rewritten every tick).
    """

    inputs = ("x_ref", "x")
    outputs = ("u", "e")
    parameters = (Param("kp", *_GAIN, tunable=True),)

    def __init__(self, kp: float) -> None:
        self.kp = self.check("kp", kp)
        self._out = [0.0, 0.0]

    def step(self, x_ref: float, x: float) -> list[float]:
        e = x_ref - x
        self._out[0] = self.kp * e
        self._out[1] = e
        return self._out
