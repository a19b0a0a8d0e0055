"""Per-tick record of the loop's inputs, commands and outputs, preallocated, with chain snapshots.

This is what deterministic replay feeds back through a chain restored from one of the
snapshots. It is a ring of fixed capacity: when the loop runs longer than the ring, the oldest
ticks are overwritten and ``overwritten`` says how many (the persistent telemetry of the CLI
issue writes to disk). Attached to a chain (``attach``, which the control loop does), it keeps
the chain's snapshot from before its first recorded tick and one every ``snapshot_every``
ticks, dropping those whose tick the ring has overwritten; so a recording that starts mid-run,
or has lost its first ticks, can still be replayed from its oldest snapshot.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from runtime.core.chain import Chain, ChainSnapshot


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
    # a snapshot takes 10-16 us on the shipped chains (dev VM), once in this many ticks
    snapshot_every: int = 1000

    def __post_init__(self) -> None:
        if self.snapshot_every < 1:
            raise ValueError(f"snapshot_every must be at least 1, got {self.snapshot_every}")
        self.ticks = np.zeros(self.capacity, dtype=np.int64)
        self.inputs = np.zeros((self.capacity, self.n_inputs))
        self.outputs = np.zeros((self.capacity, self.n_outputs))
        # (row, snapshot): the chain's state just before recorded row number `row` (0-based,
        # counted over the whole run like `count`), oldest first
        self.snapshots: deque[tuple[int, ChainSnapshot]] = deque()
        self._chain: Chain | None = None

    def attach(self, chain: Chain) -> None:
        """Keep ``chain``'s snapshots from now on, starting with its state before the next tick."""
        self._chain = chain
        self._keep(chain.snapshot())

    def record(self, k: int, inputs, outputs) -> None:
        row = self.count % self.capacity
        self.ticks[row] = k
        self.inputs[row] = inputs
        self.outputs[row] = outputs
        self.count += 1
        if self._chain is not None and self.count % self.snapshot_every == 0:
            self._keep(self._chain.snapshot())  # after tick k: the state before the next one

    def _keep(self, snap: ChainSnapshot) -> None:
        self.snapshots.append((self.count, snap))
        oldest = self.count - self.capacity  # rows before this one are overwritten
        while self.snapshots[0][0] < oldest:
            self.snapshots.popleft()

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

    def replay_start(self) -> tuple[int, ChainSnapshot]:
        """(index into ``rows()``, snapshot): the oldest held tick a replay can start from.

        Raises ValueError when no snapshot of a held tick is kept (the recorder was never
        attached to a chain, or the ring overwrote every snapshotted tick).
        """
        held = [(row, snap) for row, snap in self.snapshots if row >= self.overwritten]
        if not held:  # never attached, or the ring has overwritten every snapshotted tick
            raise ValueError(
                "the recording holds no chain snapshot of a tick it still holds: attach the "
                "recorder to the chain (the control loop does) before the ticks it records"
            )
        row, snap = held[0]  # rows overwritten since the last snapshot was kept are skipped
        return row - self.overwritten, snap
