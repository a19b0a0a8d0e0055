"""Differential adaptive velocity feedforward (thesis sec. 3.2, Paper B).

Two gains, z+ for out-stroke and z- for in-stroke motion, each adapting only while the
reference moves in its direction (Eq. 3.19-3.20), so the ratio of the two is free to differ
from the cylinder area ratio:

  dz+/dt = gamma r(v_ref, e)  if v_ref > 0, else 0                    (3.19)
  dz-/dt = 0  if v_ref > 0, else gamma r(v_ref, e)                    (3.20)
  u_ff   = z+ v_ref  if v_ref > 0, else z- v_ref                      (3.21)

with the MIT rule r = v_ref e (Eq. 3.16) or the sign-sign rule r = sign(v_ref) sign(e)
(Eq. 3.18), sign replaced by tanh(k x) with k = 100 (Paper B Eq. 12); e = x_ref - x. The gains
are integrated by backward Euler with limits (Paper B sec. 5); ``freeze`` stops adaptation.
The feedback term of Eq. 3.22 (u = kp e + u_ff) is a separate block of the chain.
The learned gains are the block's state (``AdaptiveGains``); with ``state_file`` set they are
saved to and loaded from that JSON file through the same state contract, so a trained crane
starts trained.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from control_blocks.base import Block, Param, positive
from control_blocks.integrators import BackwardEulerIntegrator
from control_blocks.validation import ParameterError, check_range, check_sample_time

RULES = ("mit", "sign_sign")


@dataclass(frozen=True)
class AdaptiveGains:
    """The learned state: z+ (``z_out``) and z- (``z_in``), s/m."""

    z_out: float
    z_in: float


class DifferentialAdaptiveFeedforward(Block):
    inputs = ("v_ref", "e")
    outputs = ("u_ff",)
    parameters = (
        Param("rule", kind="choice", choices=RULES),
        positive("gamma", tunable=True),
        Param("z_out"),
        Param("z_in"),
        Param("z_min", 0.0),
        Param("z_max"),
        positive("k_tanh"),
        Param("freeze", kind="flag", tunable=True),
        Param("state_file", kind="text", optional=True),
    )

    def __init__(
        self,
        ts: float,
        rule: str = "mit",
        gamma: float = 200.0,
        z_out: float = 0.0,
        z_in: float = 0.0,
        z_min: float = 0.0,
        z_max: float = 200.0,
        k_tanh: float = 100.0,
        freeze: bool = False,
        state_file: str | None = None,
    ) -> None:
        self.ts = check_sample_time(ts)
        self.rule = self.check("rule", rule)
        self.gamma = self.check("gamma", gamma)
        self.k_tanh = self.check("k_tanh", k_tanh)
        self.check("z_min", z_min)
        if not z_max > z_min:
            raise ParameterError(f"parameter 'z_max' ({z_max}) must be above 'z_min' ({z_min})")
        for name, v in (("z_out", z_out), ("z_in", z_in)):
            check_range(name, v, z_min, z_max)  # the declared range, narrowed to the limits
        self.freeze = self.check("freeze", freeze)
        self.state_file = state_file
        self._z0 = (float(z_out), float(z_in))
        self.z_plus = BackwardEulerIntegrator(ts, z_out, z_min, z_max)
        self.z_minus = BackwardEulerIntegrator(ts, z_in, z_min, z_max)

    def reset(self) -> None:
        self.z_plus.reset(self._z0[0])
        self.z_minus.reset(self._z0[1])

    def step(self, v_ref: float, e: float) -> float:
        if self.rule == "mit":
            rate = self.gamma * v_ref * e  # Eq. 3.16
        else:
            rate = self.gamma * math.tanh(self.k_tanh * v_ref) * math.tanh(self.k_tanh * e)  # 3.18
        if v_ref > 0.0:
            z = self.z_plus.y if self.freeze else self.z_plus.step(rate)  # Eq. 3.19
            return z * v_ref  # Eq. 3.21
        z = self.z_minus.y if self.freeze else self.z_minus.step(rate)  # Eq. 3.20
        return z * v_ref

    # ---- state ----
    def get_state(self) -> AdaptiveGains:
        return AdaptiveGains(self.z_plus.y, self.z_minus.y)

    def set_state(self, state: AdaptiveGains) -> None:
        """Take learned gains; raises ValueError (changing nothing) when one is off its limits."""
        for name, v, integ in (
            ("z_out", state.z_out, self.z_plus),
            ("z_in", state.z_in, self.z_minus),
        ):
            if not integ.lower <= v <= integ.upper:
                raise ValueError(f"{name} = {v} is outside [{integ.lower}, {integ.upper}]")
        self.z_plus.y = state.z_out
        self.z_minus.y = state.z_in

    def gains(self) -> dict[str, float]:
        return {"z_out": self.z_plus.y, "z_in": self.z_minus.y}

    # ---- persistence: the state contract, to a file ----
    def load(self, path: str | Path) -> None:
        """Start from saved gains (``reset()`` returns to them too); ValueError names the file."""
        super().load(path)
        self._z0 = (self.z_plus.y, self.z_minus.y)

    def _saved_with(self) -> dict[str, str]:
        return {"rule": self.rule}
