"""Real-time set-up of the control process, each step reported.

SCHED_FIFO priority, mlockall, CPU affinity and a frozen, disabled garbage collector. Where a
step is not permitted the runtime goes on without it: the report says what happened, and the
caller prints it once.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass(frozen=True)
class RtStep:
    name: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class RtSettings:
    enabled: bool = False
    priority: int = 80
    lock_memory: bool = True
    cpus: tuple[int, ...] = ()
    freeze_gc: bool = True


def apply_rt(settings: RtSettings) -> list[RtStep]:
    """Apply what is permitted; never raises for a missing permission."""
    steps: list[RtStep] = []
    if settings.freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
        steps.append(RtStep("gc", True, "collected, frozen and disabled for the loop"))
    if not settings.enabled:
        steps.append(RtStep("rt", False, "RT set-up off in config: normal priority"))
        return steps
    if settings.cpus:
        try:
            os.sched_setaffinity(0, set(settings.cpus))
            steps.append(RtStep("affinity", True, f"pinned to CPUs {list(settings.cpus)}"))
        except OSError as exc:
            steps.append(RtStep("affinity", False, f"not pinned: {exc.strerror}"))
    if settings.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            steps.append(RtStep("mlockall", True, "memory locked"))
        else:
            err = ctypes.get_errno()
            steps.append(RtStep("mlockall", False, f"memory not locked: {os.strerror(err)}"))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.priority))
        steps.append(RtStep("sched", True, f"SCHED_FIFO priority {settings.priority}"))
    except (OSError, AttributeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        steps.append(
            RtStep("sched", False, f"SCHED_FIFO not permitted ({reason}): normal priority")
        )
    return steps


def restore_gc() -> None:
    gc.enable()
    gc.unfreeze()


def format_report(steps: list[RtStep]) -> str:
    return "; ".join(f"{s.name}: {s.detail}" for s in steps)
