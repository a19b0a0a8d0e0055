"""The hardware-abstraction layer's one interface, whatever carries the signals.

``read()`` gives the newest value of every channel with its age and quality; ``write()``
sends every valve command (every tick, so the valves' own command timeout sees a live
controller); ``safe_state()`` puts every valve to neutral at once; ``health()`` reports per
channel; ``faults`` lists what makes the HAL unusable (bus-off, a valve fault, ...), which the
runtime turns into its safe state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

VALVES = ("slew", "main", "knuckle", "telescope", "winch")


class Quality(IntEnum):
    OK = 0
    DEGRADED = 1  # usable, but the device says so (for example an IMU flag)
    ERROR = 2  # the device reports an error: do not use
    MISSING = 3  # no value yet, or stale (no frame for `stale_periods` periods)


@dataclass
class ChannelHealth:
    received: int = 0
    rejected: int = 0
    last_rx_ns: int = 0
    period_s: float = 0.0
    reasons: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1


@dataclass
class Reading:
    """One snapshot: value, age (s) and quality per channel; NaN where there is no value."""

    values: dict[str, float]
    age_s: dict[str, float]
    quality: dict[str, Quality]

    def usable(self, channel: str) -> bool:
        return self.quality.get(channel, Quality.MISSING) <= Quality.DEGRADED and not math.isnan(
            self.values.get(channel, math.nan)
        )


class Hal(Protocol):
    channels: tuple[str, ...]
    faults: list[str]

    def read(self) -> Reading: ...

    def write(self, commands: Mapping[str, float]) -> None: ...

    def safe_state(self) -> None: ...

    def health(self) -> dict[str, ChannelHealth]: ...

    def close(self) -> None: ...


class HalError(RuntimeError):
    """The HAL cannot be opened or used; the message names the cause."""
