"""Closed loop in one process on the simulated clock: chain + plant, lockstep, fast as the CPU.

The same ``ControlLoop`` and scheduler as on the target run here; only the clock is logical
and the I/O is a plant object with ``read()`` (chain inputs) and ``step(commands)`` (one tick).
Every chain signal is logged every tick, so the result holds references, errors and commands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from runtime.core.chain import Chain, ControllerConfig
from runtime.core.clock import SimulatedClock
from runtime.core.loop import ControlLoop


class Plant(Protocol):
    def read(self) -> Sequence[float]: ...

    def step(self, commands: Sequence[float]) -> None: ...


class _PlantIO:
    def __init__(self, plant: Plant) -> None:
        self.plant = plant

    def read_inputs(self) -> Sequence[float]:
        return self.plant.read()

    def write_outputs(self, outputs: Sequence[float]) -> None:
        self.plant.step(outputs)


@dataclass
class SimResult:
    t: np.ndarray  # s, logical time of each tick
    signals: np.ndarray  # (ticks, n_signals): every chain signal
    names: list[str]
    duration_s: float
    overruns: int
    fault: str | None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[:, self.names.index(name)]


class SignalLog:
    """Every chain signal, every tick, into a preallocated array."""

    def __init__(self, chain: Chain, capacity: int) -> None:
        self.chain = chain
        self.names = sorted(chain.signal_index, key=chain.signal_index.get)
        self.data = np.zeros((capacity, len(self.names)))
        self.ticks = np.zeros(capacity, dtype=np.int64)
        self.n = 0

    def record(self, k: int) -> None:
        if self.n < len(self.ticks):
            self.ticks[self.n] = k
            self.data[self.n] = self.chain.signals
            self.n += 1

    def result(self, ts: float, overruns: int, fault: str | None) -> SimResult:
        t = self.ticks[: self.n] * ts
        return SimResult(
            t,
            self.data[: self.n].copy(),
            self.names,
            float(t[-1]) if self.n else 0.0,
            overruns,
            fault,
        )


def run_until_path_done(loop: ControlLoop, reply, settle_s: float, max_s: float) -> SignalLog:
    """Run ``loop`` until its path has finished plus ``settle_s`` (or a fault, or ``max_s``)."""
    ts = loop.cfg.ts
    log = SignalLog(loop.chain, math.ceil(max_s / ts) + 1)
    remaining = [math.ceil(settle_s / ts)]

    def tick(k: int) -> bool:
        loop.tick(k)
        log.record(k)
        if k == 0 and not reply.ok:
            raise ValueError(reply.message)
        if loop.path.state.value == "idle" and k > 0:
            remaining[0] -= 1
        return remaining[0] > 0 and loop.fault is None

    loop.scheduler.run(tick, math.ceil(max_s / ts))
    return log


def run_path(
    cfg: ControllerConfig,
    plant: Plant,
    points: Sequence[Sequence[float]],
    speeds: Sequence[float] | None = None,
    settle_s: float = 2.0,
    max_s: float = 3600.0,
) -> SimResult:
    """Start a path at t = 0, run until it has finished plus ``settle_s``; return the log."""
    loop = ControlLoop(cfg, _PlantIO(plant), SimulatedClock(), profile=False)
    reply = loop.submit("path_start", points=[list(p) for p in points], speeds=speeds)
    log = run_until_path_done(loop, reply, settle_s, max_s)
    return log.result(cfg.ts, loop.scheduler.timing.overruns, loop.fault)


def tracking_summary(result: SimResult, axes: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per actuator: max and RMS of x_ref - x, peak |u| (the valve command after deadband)."""
    out = {}
    for a in axes:
        err = result[f"path.x_ref_{a}"] - result[f"x_{a}"]
        out[a] = {
            "max_abs_error": float(np.max(np.abs(err))),
            "rms_error": float(np.sqrt(np.mean(err**2))),
            "peak_abs_u": float(np.max(np.abs(result[f"u_{a}"]))),
        }
    return out
