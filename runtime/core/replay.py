"""Deterministic replay: feed a recording's inputs and commands through a fresh chain.

Everything a tick computes depends only on the chain's state, the tick's inputs and the
command applied at that tick, so the replayed outputs must equal the recorded ones bit for bit.
A difference means hidden state (a clock read, a global, randomness) crept into the chain.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from runtime.core.chain import ControllerConfig
from runtime.core.clock import SimulatedClock
from runtime.core.loop import Command, ControlLoop
from runtime.core.recorder import TickRecorder


class _ReplayIO:
    def __init__(self) -> None:
        self.current: Sequence[float] = ()

    def read_inputs(self) -> Sequence[float]:
        return self.current

    def write_outputs(self, outputs: Sequence[float]) -> None:
        pass


def replay(cfg: ControllerConfig, recording: TickRecorder) -> TickRecorder:
    """Run the recorded ticks again; returns the new recording (compare its outputs)."""
    if recording.overwritten:
        raise ValueError(
            f"the recording lost its first {recording.overwritten} ticks (ring full): "
            "replay needs the run from its start"
        )
    ticks, inputs, _ = recording.rows()
    io = _ReplayIO()
    out = TickRecorder(recording.n_inputs, recording.n_outputs, capacity=max(len(ticks), 1))
    loop = ControlLoop(cfg, io, SimulatedClock(), recorder=out, profile=False)
    by_tick: dict[int, list] = {}
    for c in recording.commands:
        by_tick.setdefault(c.tick, []).append(c)
    for k, row in zip(ticks, inputs, strict=True):
        io.current = row.tolist()
        for c in by_tick.get(int(k), []):
            loop.slot.put(Command(c.kind, dict(c.args)))
        loop.tick(int(k))
    return out


def outputs_identical(a: TickRecorder, b: TickRecorder) -> bool:
    return bool(np.array_equal(a.rows()[2], b.rows()[2]))
