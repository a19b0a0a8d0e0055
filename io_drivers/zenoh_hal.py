"""The HAL over Zenoh to the emulator node (SIL): latest-value sensors, sequenced commands.

Sensors arrive on crane/<id>/emulator/sensors into a RingChannel(1) that ``read()`` polls
without blocking (BUSES.md); a sample whose sequence number did not advance for
``stale_periods`` ticks reads as MISSING. Commands go out every tick on
crane/<id>/emulator/valves with a sequence number, congestion control BLOCK. In lockstep mode
``write()`` asks the node for one step instead and waits for its reply: deterministic, and as
fast as both processes allow.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping

from config.bus import key, zenoh_config
from io_drivers.base import VALVES, ChannelHealth, HalError, Quality, Reading
from plant_emulator.sensors import CHANNELS


class ZenohHal:
    def __init__(
        self,
        crane_id: str = "hmf1",
        connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",),
        listen: tuple[str, ...] = (),
        lockstep: bool = False,
        period_s: float = 0.01,
        stale_periods: float = 3.0,
        connect_timeout_s: float = 30.0,
        zenoh_extra: dict | None = None,
    ) -> None:
        import zenoh

        self._zenoh = zenoh
        self.channels = CHANNELS
        self.faults: list[str] = []
        self.lockstep = lockstep
        self.period_s = period_s
        self.stale_periods = stale_periods
        self._base = key(crane_id, "emulator")
        self.session = zenoh.open(zenoh_config(listen, connect, zenoh_extra))
        self._health = {ch: ChannelHealth(period_s=period_s) for ch in CHANNELS}
        deadline = time.monotonic() + connect_timeout_s
        while not list(self.session.liveliness().get(f"{self._base}/alive", timeout=0.5)):
            if time.monotonic() > deadline:
                self.session.close()
                raise HalError(
                    f"no emulator node answers on {self._base}/alive "
                    f"within {connect_timeout_s:g} s "
                    f"(endpoints {list(connect) or list(listen)})"
                )
        self._sub = self.session.declare_subscriber(
            f"{self._base}/sensors", zenoh.handlers.RingChannel(1)
        )
        self._pub = self.session.declare_publisher(
            f"{self._base}/valves", congestion_control=zenoh.CongestionControl.BLOCK, express=True
        )
        self._seq = 0
        self._latest: dict | None = None
        self._latest_rx_ns = 0
        self._latest_seq = -1
        self._disabled = False
        if lockstep:
            self._step([0.0] * len(VALVES))
        else:  # start with a sample, not blind: wait for the first one
            while self._latest is None:
                sample = self._sub.try_recv()
                if sample is not None:
                    self._take(json.loads(sample.payload.to_bytes()))
                elif time.monotonic() > deadline:
                    self.session.close()
                    raise HalError(f"the emulator node on {self._base} publishes no sensor samples")
                else:
                    time.sleep(0.005)

    def _step(self, cmds: list[float]) -> None:
        replies = list(
            self.session.get(
                f"{self._base}/step", payload=json.dumps({"commands": cmds}), timeout=5.0
            )
        )
        if not replies or replies[0].ok is None:
            err = replies[0].err.payload.to_string() if replies else "no reply"
            if err not in self.faults:
                self.faults.append(f"emulator step failed: {err}")
            return
        self._take(json.loads(replies[0].ok.payload.to_bytes())["sensors"])

    def _take(self, msg: dict) -> None:
        if msg["seq"] != self._latest_seq:
            self._latest = msg
            self._latest_seq = msg["seq"]
            self._latest_rx_ns = time.monotonic_ns()

    def read(self) -> Reading:
        if not self.lockstep:
            sample = self._sub.try_recv()
            if sample is not None:
                try:
                    self._take(json.loads(sample.payload.to_bytes()))
                except (ValueError, KeyError):
                    for h in self._health.values():
                        h.reject("malformed")
        now = time.monotonic_ns()
        m = self._latest
        age = (now - self._latest_rx_ns) / 1e9 if m else math.inf
        stale = (not self.lockstep) and age > self.stale_periods * self.period_s
        values, ages, quality = {}, {}, {}
        for ch in CHANNELS:
            v = None if m is None else m["values"].get(ch)
            ok = m is not None and m["valid"].get(ch, False) and v is not None
            values[ch] = float(v) if v is not None else math.nan
            ages[ch] = age
            quality[ch] = Quality.OK if ok and not stale else Quality.MISSING
            if ok:
                self._health[ch].received += 1
        return Reading(values, ages, quality)

    def write(self, commands: Mapping[str, float]) -> None:
        cmds = []
        for v in VALVES:
            u = float(commands.get(v, 0.0))
            cmds.append(0.0 if self._disabled or not math.isfinite(u) else min(max(u, -1.0), 1.0))
        if self.lockstep:
            self._step(cmds)
            return
        self._seq += 1
        self._pub.put(json.dumps({"seq": self._seq, "commands": cmds}))

    def safe_state(self) -> None:
        self._disabled = True
        if not self.lockstep:
            self.write({})

    def reset(self) -> None:
        self.faults.clear()
        self._disabled = False

    def health(self) -> dict[str, ChannelHealth]:
        return self._health

    def close(self) -> None:
        self.session.close()
