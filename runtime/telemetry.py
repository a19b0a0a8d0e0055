"""Every tick recorded: a preallocated ring filled by the loop, drained by a writer thread.

The loop copies one row per tick into the ring (no I/O, no lock); the writer thread appends
the rows to ``telemetry.csv`` and hands the newest row to ``publish`` (the live state on
Zenoh). Nothing is dropped at 100 Hz; if the writer ever falls a whole ring behind, the rows
that could not be stored are counted in ``dropped`` and reported, never silently lost. In
lockstep simulation (``block_when_full``) the loop waits for the writer instead.

Format: CSV with one header line, one row per tick, SI units; ``state`` is 0 IDLE,
1 RUNNING, 2 STOPPING, 3 FAULT, 4 ESTOP. ``pandas.read_csv(path)`` or
``numpy.genfromtxt(path, delimiter=",", names=True)`` read it directly.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

STATE_CODES = {"IDLE": 0, "RUNNING": 1, "STOPPING": 2, "FAULT": 3, "ESTOP": 4}
BASE_COLUMNS = ("tick", "t", "state", "progress", "lateness_us")


class Telemetry:
    def __init__(
        self,
        columns: Sequence[str],
        path: str | Path | None,
        capacity: int = 8192,
        publish: Callable[[np.ndarray], None] | None = None,
        block_when_full: bool = False,
    ) -> None:
        self.columns = tuple(columns)
        self._ring = np.zeros((capacity, len(self.columns)))
        self._cap = capacity
        self._head = 0  # rows written by the loop
        self._tail = 0  # rows taken by the writer
        self.dropped = 0
        self.written = 0
        self._publish = publish
        self._block = block_when_full
        self._path = Path(path) if path else None
        self._file = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Telemetry:
        if self._path is not None:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self._path.open("w")
            self._file.write(",".join(self.columns) + "\n")
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
        self._thread.start()
        return self

    def row(self) -> np.ndarray | None:
        """The next row to fill, or None when the ring is full (the tick is then dropped)."""
        while self._head - self._tail >= self._cap:
            if not self._block:
                self.dropped += 1
                return None
            time.sleep(0.001)
        return self._ring[self._head % self._cap]

    def commit(self) -> None:
        self._head += 1

    def _drain(self) -> None:
        head = self._head
        if head == self._tail:
            return
        idx = np.arange(self._tail, head) % self._cap
        block = self._ring[idx]
        if self._file is not None:
            np.savetxt(self._file, block, delimiter=",", fmt="%.10g")
        self.written += len(block)
        self._tail = head
        if self._publish is not None:
            for row in block:  # the live state at the tick rate: every row, not just the last
                self._publish(row)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._drain()
            time.sleep(0.005)
        self._drain()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self._file is not None:
            self._file.close()


def read_telemetry(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a telemetry.csv by their header names (``path.x_ref_main`` and all)."""
    path = Path(path)
    with path.open() as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}
