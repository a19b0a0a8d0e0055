"""Ideal valve-controlled actuators: a fast test double, not the crane emulator.

Each actuator is a spool with a first-order lag and the valve's true deadband, and a velocity
proportional to the effective opening (v = Qmax u / A for the chamber being filled), i.e. a
perfect pressure compensator with no hydraulics, mechanics or load. It exists so the control
chain can be exercised end to end in tests and in the demo before (and beside) the physical
emulator; the seed's results are reproduced on the physical model only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class IdealAxis:
    name: str
    v_out: float  # velocity at full positive opening (Qmax / A_piston)
    v_in: float  # speed at full negative opening (Qmax / A_annulus)
    deadband_out: float
    deadband_in: float
    lower: float
    upper: float
    spool_tau: float = 0.05  # s


class IdealActuators:
    def __init__(self, axes: Sequence[IdealAxis], ts: float, positions: Sequence[float]) -> None:
        self.axes = tuple(axes)
        self.ts = ts
        self.x = [float(p) for p in positions]
        self.spool = [0.0] * len(axes)
        self._lag = [math.exp(-ts / a.spool_tau) for a in axes]

    def read(self) -> list[float]:
        return list(self.x)

    def step(self, commands: Sequence[float]) -> None:
        for i, a in enumerate(self.axes):
            self.spool[i] = commands[i] + (self.spool[i] - commands[i]) * self._lag[i]
            s = self.spool[i]
            if s > a.deadband_out:
                v = a.v_out * (s - a.deadband_out) / (1.0 - a.deadband_out)
            elif s < a.deadband_in:
                v = a.v_in * (s - a.deadband_in) / (1.0 + a.deadband_in)
            else:
                v = 0.0
            self.x[i] = min(max(self.x[i] + v * self.ts, a.lower), a.upper)


def ideal_axes_from_crane(crane, names: Sequence[str]) -> list[IdealAxis]:
    """Velocities that make the crane file's kff (= A / Qmax) the exact inverse gains."""
    out = []
    for n in names:
        a = crane.actuators[n]
        out.append(
            IdealAxis(
                n, 1.0 / a.kff_out, 1.0 / a.kff_in, a.deadband_out, a.deadband_in, a.lower, a.upper
            )
        )
    return out
