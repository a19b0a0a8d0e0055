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
from dataclasses import dataclass, replace

from config import Section, show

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


RT_KEYS = ("enabled", "priority", "lock_memory", "cpus", "freeze_gc")
MAX_CPU = 1023  # CPU_SETSIZE - 1: sched_setaffinity cannot take a larger CPU number


def parse_rt(sec: Section, base: RtSettings | None = None) -> RtSettings:
    """The ``rt:`` section of a chain or run config; a key left out keeps ``base``'s value.

    The one parser for both files (a run config's ``rt:`` overrides its chain's, key by key).
    ``cpus`` must be a list of distinct CPU numbers: a string such as "12" is refused rather
    than read as CPUs 1 and 2.
    """
    base = base or RtSettings()
    sec.reject_unknown(RT_KEYS)
    cpus = sec.raw("cpus", list(base.cpus))
    if (
        not isinstance(cpus, list)
        or not all(type(c) is int and 0 <= c <= MAX_CPU for c in cpus)
        or len(set(cpus)) != len(cpus)
    ):
        raise sec.error(
            "cpus", f"expected a list of distinct CPU numbers 0..{MAX_CPU}, got {show(cpus)}"
        )
    return replace(
        base,
        enabled=sec.boolean("enabled", base.enabled),
        priority=sec.integer("priority", base.priority, lo=1, hi=99),
        lock_memory=sec.boolean("lock_memory", base.lock_memory),
        cpus=tuple(cpus),
        freeze_gc=sec.boolean("freeze_gc", base.freeze_gc),
    )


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
