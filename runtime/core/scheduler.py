"""Fixed-period scheduler with absolute deadlines and an explicit overrun policy.

Deadlines are t0 + k T in integer nanoseconds, so the loop never drifts. A tick overruns when
it finishes after the next deadline. Policies (the LabVIEW timed-loop / ros2_control choices):

- ``skip``: drop the missed periods and resume at the next period boundary, keeping phase
  (the missed periods are counted);
- ``catch_up``: run the missed periods back to back until the loop is on time again.

``max_consecutive_overruns`` overruns in a row call the safe-state handler once. The tick
function always receives the fixed period (its index ``k`` gives logical time k T), never the
measured interval.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum

from runtime.core.clock import Clock
from runtime.core.timing import LoopTiming


class OverrunPolicy(Enum):
    SKIP = "skip"
    CATCH_UP = "catch_up"


class FixedPeriodScheduler:
    def __init__(
        self,
        clock: Clock,
        period_ns: int = 10_000_000,
        policy: OverrunPolicy = OverrunPolicy.SKIP,
        max_consecutive_overruns: int = 5,
        on_safe_state: Callable[[str], None] | None = None,
        warmup_ticks: int = 100,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        if max_consecutive_overruns < 1:
            raise ValueError(
                f"max_consecutive_overruns must be >= 1, got {max_consecutive_overruns}"
            )
        self.clock = clock
        self.period_ns = int(period_ns)
        self.policy = policy
        self.max_consecutive_overruns = max_consecutive_overruns
        self.on_safe_state = on_safe_state
        self.timing = LoopTiming(self.period_ns, warmup_ticks=warmup_ticks)
        self.safe_state_reason: str | None = None
        self._running = False

    def stop(self) -> None:
        """Ask the loop to end after the current tick (safe to call from another thread)."""
        self._running = False

    def run(self, tick: Callable[[int], bool | None], max_ticks: int | None = None) -> None:
        """Call ``tick(k)`` at t0 + k T until it returns False, ``stop()`` or ``max_ticks``."""
        clock = self.clock
        period = self.period_ns
        timing = self.timing
        t0 = clock.now_ns()
        k = 0
        executed = 0
        self._running = True
        while self._running and (max_ticks is None or executed < max_ticks):
            deadline = t0 + k * period
            clock.sleep_until(deadline)
            wake = clock.now_ns()
            keep_going = tick(k)
            end = clock.now_ns()
            executed += 1
            timing.record(wake - deadline, end - wake)
            next_deadline = deadline + period
            if end > next_deadline:
                timing.overruns += 1
                timing.consecutive_overruns += 1
                timing.last_overrun_tick = k
                if self.policy is OverrunPolicy.SKIP:
                    k_next = (end - t0) // period + 1
                    timing.missed_periods += k_next - (k + 1)
                    k = k_next
                else:
                    k += 1
                if (
                    timing.consecutive_overruns >= self.max_consecutive_overruns
                    and self.safe_state_reason is None
                ):
                    self.safe_state_reason = (
                        f"{timing.consecutive_overruns} consecutive overruns of the "
                        f"{period / 1e6:g} ms period"
                    )
                    if self.on_safe_state is not None:
                        self.on_safe_state(self.safe_state_reason)
            else:
                timing.consecutive_overruns = 0
                k += 1
            if keep_going is False:
                break
        self._running = False
