"""The HAL over CAN: python-can for the bus, the DBC message map through cantools.

The interface and channel come from configuration (socketcan on vcan0 or can0, virtual,
udp_multicast), never from code. Frames are drained without blocking at the start of each
tick; a frame with the wrong length, a bad checksum, a counter jump or a value out of range is
rejected and counted, and no exception leaves ``read()``. Faults (``faults``, which the
runtime turns into its safe state): bus-off or too many error frames, a valve reporting a
fault or going silent, a transmit queue that stays full. A fault that recurs (an error-frame
storm: one per frame) is counted, not appended again, so ``faults`` and the fault message stay
a few short strings and each frame costs a dict lookup. A sensor channel with no frame for
``stale_periods`` of its periods reads as MISSING. ``safe_state()`` never raises: a send that
fails is counted, and the valves' own command timeout takes them to neutral.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import can

from config import ConfigError, Section
from contracts.can_frames import (
    FAULT_CODES,
    IMU_QUALITY,
    SECTIONS,
    SENSOR_SIGNALS,
    VALVE_NAMES,
    VALVE_STATE,
    Counters,
    FrameError,
    MessageMap,
    open_bus,
)
from contracts.hal import ChannelHealth, Faults, HalContext, Quality, Reading

CAN_ERR_BUSOFF = 0x40  # linux/can/error.h: error class "bus off"


class CanHal:
    def __init__(
        self,
        bus: can.BusABC,
        mm: MessageMap | None = None,
        stale_periods: float = 3.0,
        max_error_frames: int = 1,
        tx_fail_ticks: int = 3,
        max_frames_per_read: int = 1000,
        clock: Callable[[], int] = time.monotonic_ns,
        log: str | None = None,
    ) -> None:
        self.bus = bus
        # every frame in and out, in python-can's candump-style .log format (or .asc, .blf)
        self._log = can.Logger(log) if log else None
        self.mm = mm or MessageMap()
        self.stale_periods = stale_periods
        self.max_error_frames = max_error_frames
        self.tx_fail_ticks = tx_fail_ticks
        self.max_frames = max_frames_per_read
        self.clock = clock
        self.channels = tuple(SENSOR_SIGNALS)
        self.faults = Faults()
        self.truth = None  # a real or remote plant: no ground truth
        self._values = dict.fromkeys(self.channels, math.nan)
        self._quality_flag = dict.fromkeys(self.channels, Quality.OK)
        self._rx_ns = dict.fromkeys(self.channels, 0)
        self._period = {ch: self.mm.cycle_s(msg) for ch, (msg, _, _) in SENSOR_SIGNALS.items()}
        self._health = {ch: ChannelHealth(period_s=self._period[ch]) for ch in self.channels}
        self._by_message: dict[str, list[str]] = {}
        for ch, (msg, _, _) in SENSOR_SIGNALS.items():
            self._by_message.setdefault(msg, []).append(ch)
        self._counters = Counters()
        self._tx_counter: dict[str, int] = {}
        self._status_rx_ns = dict.fromkeys(VALVE_NAMES, 0)
        self._status_period = self.mm.cycle_s("ValveStatus_Main")
        self.valve_state = dict.fromkeys(VALVE_NAMES, "unknown")
        self.frames = 0  # every frame read: = accepted + rejected + error_frames
        self.accepted = 0
        self.error_frames = 0
        self.rejected = 0
        self.unknown_frames = 0
        self.tx_errors = 0
        self._tx_failing = 0
        self._disabled = False
        self._opened_ns = clock()

    # ---- receive ----
    def _fault(self, text: str) -> None:
        self.faults.add(text)

    def _handle(self, msg: can.Message, now: int) -> None:
        try:
            self._take(msg, now)
        except Exception as exc:  # a frame nothing above foresaw: rejected, never raised
            self.rejected += 1
            name = self.mm.name_of(getattr(msg, "arbitration_id", -1))
            for ch in self._by_message.get(name, ()):
                self._health[ch].reject(f"internal: {type(exc).__name__}")

    def _take(self, msg: can.Message, now: int) -> None:
        if msg.is_error_frame:
            self.error_frames += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self._fault("CAN bus-off")
            elif self.error_frames >= self.max_error_frames:
                self._fault("CAN error frames")  # counted in faults and error_frames
            return
        try:
            name, sig = self.mm.decode(msg)
        except FrameError as exc:
            self.rejected += 1
            if exc.reason == "unknown_id":
                self.unknown_frames += 1
                return
            for ch in self._by_message.get(self.mm.name_of(msg.arbitration_id), ()):
                self._health[ch].reject(exc.reason)
            return
        if "AliveCounter" in sig and not self._counters.check(name, int(sig["AliveCounter"])):
            self.rejected += 1
            for ch in self._by_message.get(name, ()):
                self._health[ch].reject("counter")
            return
        if name.startswith("ValveStatus_"):
            valve = VALVE_NAMES[SECTIONS.index(name.removeprefix("ValveStatus_"))]
            self._status_rx_ns[valve] = now
            state = int(sig["State"])
            self.valve_state[valve] = VALVE_STATE[state]
            if state == 1:
                code = int(sig["FaultCode"])
                self._fault(f"valve {valve} reports a fault: {FAULT_CODES.get(code, code)}")
        for ch in self._by_message.get(name, ()):
            _, signal, factor = SENSOR_SIGNALS[ch]
            self._values[ch] = sig[signal] * factor
            self._rx_ns[ch] = now
            h = self._health[ch]
            h.received += 1
            h.last_rx_ns = now
            if ch in IMU_QUALITY:
                self._quality_flag[ch] = Quality(int(sig[IMU_QUALITY[ch]]))
        self.accepted += 1

    def read(self) -> Reading:
        now = self.clock()
        for _ in range(self.max_frames):
            try:
                msg = self.bus.recv(timeout=0.0)
            except Exception as exc:  # can.CanError, or the OS under it
                self._fault(f"CAN receive error: {exc}"[:80])
                break
            if msg is None:
                break
            self.frames += 1
            if self._log is not None:
                try:
                    self._log(msg)
                except Exception:
                    self._fault("CAN log write failed")
            self._handle(msg, now)
        values, ages, quality = {}, {}, {}
        for ch in self.channels:
            rx = self._rx_ns[ch]
            age = (now - rx) / 1e9 if rx else math.inf
            stale = age > self.stale_periods * self._period[ch]
            values[ch] = self._values[ch]
            ages[ch] = age
            quality[ch] = Quality.MISSING if stale else self._quality_flag[ch]
        # a valve that stops reporting is a fault (its commands may not arrive either)
        limit = self.stale_periods * self._status_period * 1e9
        if now - self._opened_ns > limit:
            for v, rx in self._status_rx_ns.items():
                if now - rx > limit:
                    self._fault(f"valve {v} stopped reporting")
        return Reading(values, ages, quality)

    # ---- transmit ----
    def _send(self, name: str, signals: dict) -> bool:
        c = self._tx_counter.get(name, -1) + 1
        self._tx_counter[name] = c
        try:
            msg = self.mm.encode(name, signals, c)
            self.bus.send(msg, timeout=0.0)
            if self._log is not None:
                msg.timestamp = time.time()
                self._log(msg)
            return True
        except Exception:  # can.CanError, OSError from the socket, a closed bus...
            self.tx_errors += 1
            return False

    def write(self, commands: Mapping[str, float]) -> None:
        ok = True
        for valve, section in zip(VALVE_NAMES, SECTIONS, strict=True):
            u = float(commands.get(valve, 0.0))
            if self._disabled or not math.isfinite(u):
                u, mode = 0.0, 0
            else:
                u, mode = min(max(u, -1.0), 1.0), 1
            ok &= self._send(f"ValveCmd_{section}", {"Setpoint": round(u, 3), "Mode": mode})
        self._tx_failing = 0 if ok else self._tx_failing + 1
        if self._tx_failing >= self.tx_fail_ticks:
            self._fault(f"CAN transmit queue full for {self.tx_fail_ticks} ticks")

    def safe_state(self) -> None:
        """Every valve to neutral and disabled, now; stays so until ``reset()``. Never raises:
        if the bus refuses the frames, the valves' command timeout takes them to neutral."""
        self._disabled = True
        try:
            self.write({})
        except Exception as exc:
            self._fault(f"CAN safe state not sent: {type(exc).__name__}")

    def reset(self) -> None:
        """Clear latched HAL faults and the valves' latched faults (ValveReset to all)."""
        self.faults.clear()
        self.error_frames = 0
        self._tx_failing = 0
        self._disabled = False
        self._send("ValveReset", {"Section": 15})

    def health(self) -> dict[str, ChannelHealth]:
        return self._health

    def counters(self) -> dict[str, int]:
        return {
            "frames": self.frames,
            "accepted": self.accepted,
            "rejected": self.rejected,
            "unknown_frames": self.unknown_frames,
            "error_frames": self.error_frames,
            "tx_errors": self.tx_errors,
        }

    def close(self) -> None:
        if self._log is not None:
            self._log.stop()
        self.bus.shutdown()


# python-can bus options are keyword arguments of plain scalar types (bitrate, port, fd, ...)
_OPTION_TYPES = (str, int, float, bool)


def from_config(sec: Section, ctx: HalContext) -> CanHal:
    """The ``can`` backend: python-can with the DBC, from the ``hal:`` section."""
    c = sec.section("can")
    c.reject_unknown(
        (
            "interface",
            "channel",
            "dbc",
            "options",
            "stale_periods",
            "max_error_frames",
            "tx_fail_ticks",
            "log",
        )
    )
    interface, channel = c.string("interface"), c.string("channel")
    options = c.raw("options", {})
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise c.error("options", f"expected a mapping of python-can bus options, got {options!r}")
    for name, value in options.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise c.error("options", f"option name {name!r} is not a python-can keyword")
        if not isinstance(value, _OPTION_TYPES):
            raise c.error(
                f"options.{name}", f"expected a string, number or true/false, got {value!r}"
            )
    mm = _message_map(c, MessageMap) if c.has("dbc") else MessageMap()
    stale = c.number("stale_periods", 3.0, lo=1.0)
    max_err = c.integer("max_error_frames", 1, lo=1)
    tx_fail = c.integer("tx_fail_ticks", 3, lo=1)
    log = c.string("log", None) if c.has("log") else None
    try:
        bus = open_bus(interface, channel, **options)
    except TypeError as exc:  # an option this interface does not take
        raise c.error("options", f"not accepted by interface {interface!r}: {exc}") from None
    return CanHal(
        bus, mm, stale_periods=stale, max_error_frames=max_err, tx_fail_ticks=tx_fail, log=log
    )


def _message_map(c: Section, message_map):
    """The DBC named by ``dbc``, relative to the run config's folder like its other files."""
    dbc = Path(c.string("dbc"))
    if not dbc.is_absolute():
        dbc = Path(c.file).parent / dbc
    if not dbc.is_file():
        raise c.error("dbc", f"DBC file {dbc} not found")
    try:
        return message_map(dbc)
    except ConfigError:
        raise
    except Exception as exc:  # cantools raises its own parse errors, not one base class
        raise c.error("dbc", f"cannot load DBC file {dbc}: {exc}") from None
