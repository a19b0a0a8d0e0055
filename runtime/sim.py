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

from runtime.chain import ControllerConfig
from runtime.clock import SimulatedClock
from runtime.loop import ControlLoop
from runtime.recorder import TickRecorder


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
    names = sorted(loop.chain.signal_index, key=loop.chain.signal_index.get)
    reply = loop.submit("path_start", points=[list(p) for p in points], speeds=speeds)
    ts = cfg.ts
    max_ticks = math.ceil(max_s / ts)
    settle_ticks = math.ceil(settle_s / ts)
    log = TickRecorder(0, len(names), capacity=max_ticks + 1)
    remaining_after_end = [settle_ticks]

    def tick(k: int) -> bool:
        loop.tick(k)
        log.record(k, (), loop.chain.signals)
        if k == 0 and not reply.ok:
            raise ValueError(reply.message)
        if loop.path.state.value == "idle" and k > 0:
            remaining_after_end[0] -= 1
        return remaining_after_end[0] > 0 and loop.fault is None

    loop.scheduler.run(tick, max_ticks)
    ticks, _, sig = log.rows()
    return SimResult(
        t=ticks * ts,
        signals=sig.copy(),
        names=names,
        duration_s=float(ticks[-1] * ts),
        overruns=loop.scheduler.timing.overruns,
        fault=loop.fault,
    )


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
