"""Per-tick record of the loop's inputs, commands and outputs, preallocated.

This is what deterministic replay feeds back through a fresh chain. It is a ring of fixed
capacity: when the loop runs longer than the ring, the oldest ticks are overwritten and
``overwritten`` says how many (the persistent telemetry of the CLI issue writes to disk).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CommandRecord:
    tick: int
    kind: str
    args: dict
    ok: bool


@dataclass
class TickRecorder:
    n_inputs: int
    n_outputs: int
    capacity: int = 360_000  # one hour at 100 Hz
    count: int = 0
    commands: list[CommandRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ticks = np.zeros(self.capacity, dtype=np.int64)
        self.inputs = np.zeros((self.capacity, self.n_inputs))
        self.outputs = np.zeros((self.capacity, self.n_outputs))

    def record(self, k: int, inputs, outputs) -> None:
        row = self.count % self.capacity
        self.ticks[row] = k
        self.inputs[row] = inputs
        self.outputs[row] = outputs
        self.count += 1

    def command(self, k: int, kind: str, args: dict, ok: bool) -> None:
        self.commands.append(CommandRecord(k, kind, args, ok))

    @property
    def overwritten(self) -> int:
        return max(self.count - self.capacity, 0)

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ticks, inputs, outputs) in time order, for the ticks still held."""
        n = min(self.count, self.capacity)
        if self.count <= self.capacity:
            return self.ticks[:n], self.inputs[:n], self.outputs[:n]
        start = self.count % self.capacity
        order = np.r_[start : self.capacity, 0:start]
        return self.ticks[order], self.inputs[order], self.outputs[order]
