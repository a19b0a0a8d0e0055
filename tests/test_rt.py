"""RT set-up: each step reported; without permission the loop runs at normal priority."""

import gc
import os

import pytest

from runtime.core import rt
from runtime.core.rt import RtSettings, apply_rt, restore_gc


@pytest.fixture(autouse=True)
def _restore():
    yield
    restore_gc()


def test_disabled_rt_freezes_gc_and_says_normal_priority():
    steps = apply_rt(RtSettings(enabled=False))
    names = {s.name: s for s in steps}
    assert names["gc"].ok and not gc.isenabled()
    assert "normal priority" in names["rt"].detail


def test_denied_sched_fifo_is_reported_not_raised(monkeypatch):
    def deny(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", deny)
    monkeypatch.setattr(os, "sched_setaffinity", deny)

    class NoLock:
        def mlockall(self, flags):
            return -1

    monkeypatch.setattr(rt.ctypes, "CDLL", lambda *a, **k: NoLock())
    monkeypatch.setattr(rt.ctypes, "get_errno", lambda: 1)
    steps = apply_rt(RtSettings(enabled=True, priority=80, cpus=(1,)))
    by = {s.name: s for s in steps}
    assert not by["sched"].ok and "SCHED_FIFO not permitted" in by["sched"].detail
    assert "normal priority" in by["sched"].detail
    assert not by["affinity"].ok and not by["mlockall"].ok
    assert "not permitted" in rt.format_report(steps)
