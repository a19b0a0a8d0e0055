"""`crane emulator --transport can`: the emulator's CAN devices on a python-can bus, in real time.

Runs the plant on its own 10 ms clock (absolute deadlines), exchanging only CAN frames with
the controller. After a stall of the host it runs the missed ticks back to back (up to
``MAX_CATCH_UP``), because the real crane does not pause either. On SIGINT/SIGTERM it
writes the valve modules' counters (commands, rejected
frames, command timeouts) to ``--summary`` and exits.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

from contracts.can_frames import open_bus
from contracts.hal import HalError
from plant_emulator.can_face import CanDevices
from plant_emulator.model import CraneEmulator

MAX_CATCH_UP = 10  # ticks run back to back after a stall before the rest are skipped


def run_can_node(
    emu: CraneEmulator,
    interface: str,
    channel: str,
    options: dict,
    command_timeout_s: float,
    summary: str | None,
    max_seconds: float | None = None,
) -> int:
    try:
        bus = open_bus(interface, channel, **options)
    except HalError as exc:
        print(f"crane emulator: {exc}", flush=True)
        return 1
    devices = CanDevices(emu, bus, command_timeout_s=command_timeout_s)
    stop = [False]

    def on_signal(signum, _frame):
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    period = round(emu.params.tick_s * 1e9)
    t0 = time.monotonic_ns()
    k = 0
    late = 0
    print(f"emulator CAN devices on {interface}:{channel}", flush=True)
    try:
        while not stop[0] and (max_seconds is None or k * emu.params.tick_s < max_seconds):
            devices.tick()
            k += 1
            deadline = t0 + k * period
            behind = (time.monotonic_ns() - deadline) // period
            if behind > 0:
                late += 1  # a stall: catch up at once, so plant time keeps up with wall time
                if behind > MAX_CATCH_UP:
                    k += behind - MAX_CATCH_UP  # too far behind: skip, keeping phase
                continue
            time.sleep(max(deadline - time.monotonic_ns(), 0) / 1e9)
    finally:
        status = {
            "ticks": devices.k,
            "late_ticks": late,
            "bad_frames": devices.bad_frames,
            "valves": devices.status(),
        }
        if summary:
            Path(summary).write_text(json.dumps(status, indent=2))
        bus.shutdown()
    return 0
