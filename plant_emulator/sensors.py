"""The crane's sensors as the controller sees them: noise, quantisation, IMU drift, faults.

Every random number comes from one seeded generator, so a run reproduces exactly. Faults are
switched per channel at run time: ``freeze`` holds the last value, ``dropout`` reports no value
(NaN, marked invalid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STROKES = ("main_stroke", "knuckle_stroke", "telescope_stroke")
PRESSURES = tuple(f"p_{a}_{s}" for a in ("slew", "main", "knuckle", "telescope") for s in "ab")
SPOOLS = tuple(f"spool_{a}" for a in ("slew", "main", "knuckle", "telescope"))
CHANNELS = ("slew_angle", *STROKES, *PRESSURES, "imu_alpha", "imu_beta", "wire_length", *SPOOLS)


@dataclass(frozen=True)
class SensorSample:
    tick: int
    t: float
    values: dict[str, float]
    valid: dict[str, bool]


def _quantise(value: float, step: float) -> float:
    return round(value / step) * step if step > 0 else value


class SensorModel:
    def __init__(self, params, seed: int = 0) -> None:
        s = params.sensors
        self._seed = seed
        self._res = {
            "slew_angle": (s["slew_resolution"], s["slew_noise"]),
            **{c: (s["stroke_resolution"], s["stroke_noise"]) for c in STROKES},
            **{c: (s["pressure_resolution"], s["pressure_noise"]) for c in PRESSURES},
            "imu_alpha": (s["imu_resolution"], s["imu_noise"]),
            "imu_beta": (s["imu_resolution"], s["imu_noise"]),
            "wire_length": (s["wire_resolution"], 0.0),
        }
        self._drift_rate = s["imu_drift_rate"]
        self._drift_limit = s["imu_drift_limit"]
        self._dt = params.tick_s
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(self._seed if seed is None else seed)
        self._drift = [0.0, 0.0]
        self.frozen: dict[str, float] = {}
        self.dropped: set[str] = set()
        self._last: dict[str, float] = {}

    def freeze(self, channel: str) -> None:
        self._check(channel)
        self.frozen[channel] = self._last.get(channel, math.nan)

    def dropout(self, channel: str) -> None:
        self._check(channel)
        self.dropped.add(channel)

    def clear(self, channel: str | None = None) -> None:
        if channel is None:
            self.frozen.clear()
            self.dropped.clear()
            return
        self._check(channel)
        self.frozen.pop(channel, None)
        self.dropped.discard(channel)

    @staticmethod
    def _check(channel: str) -> None:
        if channel not in CHANNELS:
            raise ValueError(
                f"unknown sensor channel {channel!r} (channels: {', '.join(CHANNELS)})"
            )

    def sample(self, truth, tick: int) -> SensorSample:
        rng = self._rng
        # IMU drift: a bounded random walk (the seed saw up to about 0.02 rad)
        step = self._drift_rate * math.sqrt(self._dt)
        for i in range(2):
            self._drift[i] = min(
                max(self._drift[i] + step * rng.standard_normal(), -self._drift_limit),
                self._drift_limit,
            )
        raw = {
            "slew_angle": truth.actuators["slew"],
            "main_stroke": truth.actuators["main"],
            "knuckle_stroke": truth.actuators["knuckle"],
            "telescope_stroke": truth.actuators["telescope"],
            "imu_alpha": truth.alpha + self._drift[0],
            "imu_beta": truth.beta + self._drift[1],
            "wire_length": truth.wire_length,
        }
        for a, (pa, pb) in truth.pressures.items():
            raw[f"p_{a}_a"] = pa
            raw[f"p_{a}_b"] = pb
        values, valid = {}, {}
        noise = rng.standard_normal(len(CHANNELS))
        for i, ch in enumerate(CHANNELS):
            if ch.startswith("spool_"):
                v = truth.spools[ch[6:]]
            else:
                res, sigma = self._res[ch]
                v = _quantise(raw[ch] + sigma * noise[i], res)
            if ch in self.dropped:
                values[ch], valid[ch] = math.nan, False
                continue
            if ch in self.frozen:
                v = self.frozen[ch]
            values[ch], valid[ch] = v, True
            self._last[ch] = v
        return SensorSample(tick=tick, t=truth.t, values=values, valid=valid)
