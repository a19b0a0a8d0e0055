"""The EHA drives' side of the CAN and Zenoh HALs attacked as a hostile bus node or peer would:
frames of a drive's id in another format, a drive that goes on operating once commanded off,
the e-stop during the CiA 402 enable sequence, reset storms with a faulted drive, frames
drained late, oversized or hostile Zenoh drive reports, hostile run-config drive keys; and a
seeded fuzz of drive frames and messages with read/write/safe_state/reset in between. Each
must never raise, must fault in the tick it arrives, and the e-stop must work after it.
CAN runs on python-can's in-process virtual bus in logical time; Zenoh on loopback."""

from __future__ import annotations

import itertools
import json
import math
import random
import time

import can
import pytest

from config import ConfigError, Section
from contracts.can_frames import (
    CW_FAULT_RESET,
    CW_OPERATE,
    CW_SHUTDOWN,
    SW_LH_OPEN,
    SW_OPERATION_ENABLED,
    MessageMap,
    checksum,
)
from contracts.hal import DRIVE_OFF_GRACE_S, RESET_ACK_S, ResetAck
from io_drivers.can_hal import CanHal
from io_drivers.factory import DriveOptions, drive_options

MM = MessageMap()
DRIVES = DriveOptions(names=("main", "knuckle"))
TICK_NS = 10_000_000
_names = itertools.count()
_DRIVE_MSGS = [f"{k}_{s}" for s in ("Main", "Knuckle") for k in ("DriveStatus", "DriveStatus2")]
_OK_STATUS = {"StatusWord": 0x13, "ActualVelocity": 0, "Torque": 0.0}  # switched on, idle
_OK_STATUS2 = {"DcLinkVoltage": 565.0, "FaultCode": 0, "LoadHolding": 0}


class Bench:
    """The controller's CAN HAL and a hostile node on one virtual bus, in logical time."""

    def __init__(self, drives: DriveOptions = DRIVES, **kw) -> None:
        self.t = 0
        name = f"atk{next(_names)}"
        self.hal_bus = can.Bus(interface="virtual", channel=name)
        self.raw = can.Bus(interface="virtual", channel=name)
        self.hal = CanHal(self.hal_bus, clock=lambda: self.t, drives=drives, **kw)
        self._counter: dict[str, int] = {}

    def send(self, name: str, signals: dict, counter: int | None = None) -> can.Message:
        """A well-formed frame of ``name`` with the next counter (or ``counter``)."""
        c = self._counter.get(name, -1) + 1 if counter is None else counter
        self._counter[name] = c
        m = MM.encode(name, signals, c)
        self.raw.send(m)
        return m

    def report(self, axes=("main", "knuckle"), status=None, status2=None, heartbeat=True):
        """One healthy round of every drive's reports (status words as given), each at its
        DBC rate: DriveStatus every 10 ms tick, DriveStatus2 every other."""
        for a in axes:
            s = a.capitalize()
            self.send(f"DriveStatus_{s}", {**_OK_STATUS, **(status or {})})
            if self.t // TICK_NS % 2 == 0:
                self.send(f"DriveStatus2_{s}", {**_OK_STATUS2, **(status2 or {})})
            if heartbeat:
                self.send(f"Heartbeat_Drive_{s}", {"NmtState": 5})

    def drive_faults(self) -> list[str]:
        """The HAL's faults about drives (no valve reports here: those are not under test)."""
        return [f for f in self.hal.faults if f.startswith("drive")]

    def tick(self, commands: dict | None = None, **report):
        self.t += TICK_NS
        self.report(**report)
        r = self.hal.read()
        self.hal.write(commands or {})
        return r

    def sent(self) -> dict[str, list[dict]]:
        out: dict[str, list[dict]] = {}
        while (m := self.raw.recv(timeout=0.0)) is not None:
            name, sig = MM.decode(m)
            out.setdefault(name, []).append(sig)
        return out

    def close(self) -> None:
        self.hal_bus.shutdown()
        self.raw.shutdown()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def assert_safe(b: Bench) -> None:
    """What the HAL sent last: every valve neutral and off, every drive shut down."""
    frames = b.sent()
    for a in DRIVES.names:
        cmd = frames[f"DriveCmd_{a.capitalize()}"][-1]
        assert cmd == {**cmd, "TargetVelocity": 0, "ControlWord": CW_SHUTDOWN}, (a, cmd)
    for name, sigs in frames.items():
        if name.startswith("ValveCmd_"):
            assert sigs[-1]["Mode"] == 0 and sigs[-1]["Setpoint"] == 0, (name, sigs[-1])


# ---- frame formats ----
@pytest.mark.parametrize(
    "fmt",
    [{"is_extended_id": True}, {"is_remote_frame": True}, {"is_fd": True}],
    ids=["extended", "remote", "fd"],
)
def test_a_frame_with_a_drives_id_number_in_another_format_is_not_the_drives(bench, fmt):
    """Found: a 29-bit frame 0x000002A8 from another node (or a CAN FD one) was decoded as
    DriveStatus2_Main and its contents taken: any node could set a drive's state."""
    good = MM.encode("DriveStatus2_Main", {**_OK_STATUS2, "FaultCode": 4}, 0)
    bench.raw.send(
        can.Message(
            arbitration_id=good.arbitration_id,
            data=good.data,
            dlc=8,
            check=False,
            **{"is_extended_id": False, **fmt},
        )
    )
    bench.hal.read()
    assert bench.hal.accepted == 0 and bench.hal.rejected == 1
    assert bench.hal.health()["drive_main"].reasons == {"format": 1}
    assert bench.hal.drive_state["main"].fault_code == 0 and not bench.drive_faults()


# ---- a drive that does not obey ----
def test_a_drive_that_operates_while_commanded_off_is_a_fault(bench):
    """Found: a drive that went on reporting "operation enabled" (and its poppets open)
    after the HAL's safe state was never noticed: the e-stop's shutdown could be ignored."""
    for _ in range(5):
        bench.tick({"main": 0.2, "lh_main": 1.0})
    assert bench.sent()["DriveCmd_Main"][-1]["ControlWord"] & CW_OPERATE == CW_OPERATE
    live = {"StatusWord": 0x17 | SW_OPERATION_ENABLED | SW_LH_OPEN}
    for _ in range(3):  # operating and commanded on: nothing wrong
        bench.tick({"main": 0.2, "lh_main": 1.0}, status=live, status2={"LoadHolding": 3})
    assert not bench.drive_faults()
    bench.hal.safe_state()
    grace = round(DRIVE_OFF_GRACE_S / 0.01)
    for _ in range(grace):  # the reports in flight, and a drive's reaction time: not yet
        bench.t += TICK_NS
        bench.report(status=live, status2={"LoadHolding": 3})
        bench.hal.read()
        bench.hal.safe_state()
    assert not bench.drive_faults(), bench.drive_faults()
    bench.t += TICK_NS
    bench.report(status=live, status2={"LoadHolding": 3})
    bench.hal.read()
    assert "drive main operates although commanded off" in bench.hal.faults
    assert "drive knuckle operates although commanded off" in bench.hal.faults
    bench.hal.safe_state()
    assert_safe(bench)


def test_a_drive_that_obeys_its_shutdown_raises_nothing(bench):
    for _ in range(5):
        bench.tick({"main": 0.2})
    bench.hal.safe_state()
    live = {"StatusWord": 0x17 | SW_OPERATION_ENABLED}
    for _ in range(2):  # two reports in flight, then disabled
        bench.t += TICK_NS
        bench.report(status=live)
        bench.hal.read()
    for _ in range(50):
        bench.tick({"main": 0.2})
        bench.hal.safe_state()
    assert not bench.drive_faults(), bench.drive_faults()


# ---- sequences ----
def test_e_stop_during_the_enable_sequence_shuts_the_drives_down_at_once(bench):
    bench.tick({"main": 0.5})  # shutdown
    bench.tick({"main": 0.5})  # switch on
    bench.sent()
    bench.hal.safe_state()  # before "enable operation"
    assert_safe(bench)
    for _ in range(5):
        bench.tick({"main": 0.5})
        bench.hal.safe_state()
    assert_safe(bench)
    assert all(s["ControlWord"] == CW_SHUTDOWN for s in bench.sent().get("DriveCmd_Main", []))


def test_a_reset_storm_with_a_faulted_drive_never_raises_and_the_fault_stays(bench):
    """Reset after reset (the operator's finger on the button) while the main drive keeps
    reporting a fault: the first reset waits ``RESET_ACK_S`` for the drive to take it, and
    from then every read faults again (a drive that did not take a reset gets no wait on the
    next); the e-stop works between and after."""
    for _ in range(5):
        bench.tick({"main": 0.3})
    wait = round(RESET_ACK_S / 0.01) + 1
    for i in range(wait + 62):  # not ending on an e-stop: the last resets are looked at below
        bench.hal.reset()
        if i % 3 == 0:
            bench.hal.reset()  # twice, no write between
        r = bench.tick({"main": 0.3}, status2={"FaultCode": 4})
        assert r is not None
        if i >= wait and bench.t // TICK_NS % 2 == 0:  # a tick with a DriveStatus2
            assert "drive main: drive fault" in bench.hal.faults, i
        if i % 5 == 0:
            bench.hal.safe_state()
            assert_safe(bench)
    frames = bench.sent()
    assert any(s["ControlWord"] == CW_FAULT_RESET for s in frames["DriveCmd_Main"])
    bench.hal.safe_state()
    assert_safe(bench)


def test_a_drive_fault_arriving_in_the_read_after_a_reset_is_a_fault_in_that_read(bench):
    for _ in range(5):
        bench.tick({"main": 0.3})
    bench.hal.reset()
    assert not bench.drive_faults()
    bench.t += TICK_NS
    bench.send("DriveStatus_Main", {**_OK_STATUS, "StatusWord": 0x08})  # fault bit
    bench.hal.read()
    assert "drive main reports a fault in its status word" in bench.hal.faults


def test_drive_frames_when_the_hal_lists_no_drives_are_a_fault_never_a_crash():
    b = Bench(drives=DriveOptions())
    try:
        b.t += TICK_NS
        b.report()
        b.hal.read()
        b.hal.write({"main": 0.5, "lh_main": 1.0})
        assert "drive main is on the bus but not in this HAL's drives" in b.hal.faults
        assert "drive knuckle is on the bus but not in this HAL's drives" in b.hal.faults
        assert not any(n.startswith("DriveCmd") for n in b.sent())  # it commands none
    finally:
        b.close()


# ---- frame times ----
class _Clocks:
    def __init__(self) -> None:
        self.mono_ns = 5_000_000_000
        self.wall = 1_700_000_000.0

    def advance(self, s: float) -> None:
        self.mono_ns += round(s * 1e9)
        self.wall += s


def _stamped_bench(clocks: _Clocks) -> tuple[CanHal, can.BusABC, can.BusABC]:
    name = f"ts{next(_names)}"
    hal_bus = can.Bus(interface="virtual", channel=name)
    raw = can.Bus(interface="virtual", channel=name, preserve_timestamps=True)
    hal = CanHal(hal_bus, clock=lambda: clocks.mono_ns, frame_clock=lambda: clocks.wall)
    return hal, hal_bus, raw


def test_a_frame_drained_late_keeps_its_real_age():
    """Known defect: every frame of a read was stamped with the read's start, so a frame
    queued 25 ms before a late read looked 0 s old (masked staleness)."""
    clocks = _Clocks()
    hal, hal_bus, raw = _stamped_bench(clocks)
    try:
        clocks.advance(1.0)
        m = MM.encode("Stroke_Main", {"Position": 1.5, "Velocity": 0.0}, 0)
        m.timestamp = clocks.wall  # received now...
        raw.send(m)
        clocks.advance(0.025)  # ...and drained 25 ms later (a slow tick)
        r = hal.read()
        assert r.age_s["main_stroke"] == pytest.approx(0.025, abs=1e-6)
        rx = hal.health()["main_stroke"].last_rx_ns
        assert rx == pytest.approx(clocks.mono_ns - 25_000_000, abs=1000)
        clocks.advance(0.010)  # Stroke_Main is a 10 ms message: 3 periods is the limit
        r = hal.read()
        assert r.age_s["main_stroke"] == pytest.approx(0.035, abs=1e-6)
        assert r.quality["main_stroke"].name == "MISSING"  # stale, as it really is
        assert hal.untimed_frames == 0
    finally:
        hal_bus.shutdown()
        raw.shutdown()


def _valve_status(raw: can.BusABC, clocks: _Clocks, state: int, counter: int) -> None:
    m = MM.encode("ValveStatus_Main", {"ActualSpool": 0.0, "State": state, "FaultCode": 1}, counter)
    m.timestamp = clocks.wall
    raw.send(m)


def test_a_valve_fault_sent_before_a_reset_and_drained_after_it_does_not_latch_again():
    """Found by the vcan guest's frozen-runtime scenario: the valves' command-timeout status
    frames queued in the socket while the runtime was stopped were drained after the
    operator's reset and latched the cleared fault again (path B refused)."""
    clocks = _Clocks()
    hal, hal_bus, raw = _stamped_bench(clocks)
    try:
        clocks.advance(1.0)
        _valve_status(raw, clocks, 1, 0)  # the valve's fault, received before the reset...
        clocks.advance(0.005)
        hal.reset()  # ...which the operator sends before the loop drained it
        clocks.advance(0.005)
        hal.read()
        assert not any("valve main" in f for f in hal.faults)
    finally:
        hal_bus.shutdown()
        raw.shutdown()


def test_a_valve_fault_sent_after_the_reset_but_before_the_valve_took_it_does_not_latch():
    """Found by the vcan guest on a slow (non-KVM) guest in CI: the valve sent its periodic
    status, still latched, after the reset frame went out but before it handled it; the frame
    was received after the reset by its own stamp and latched the cleared fault again."""
    clocks = _Clocks()
    hal, hal_bus, raw = _stamped_bench(clocks)
    try:
        clocks.advance(1.0)
        _valve_status(raw, clocks, 1, 0)  # latched: the runtime faults, the operator resets
        hal.read()
        assert "valve main reports a fault: command timeout" in hal.faults
        hal.reset()
        for k in range(1, 21):  # 200 ms of the valve still reporting its latched fault
            clocks.advance(0.010)
            _valve_status(raw, clocks, 1, k)
            hal.read()
        assert not any("valve main" in f for f in hal.faults)
        clocks.advance(0.010)
        _valve_status(raw, clocks, 2, 21)  # it took the reset (operational)
        hal.read()
        clocks.advance(0.010)
        _valve_status(raw, clocks, 1, 22)  # a new fault: believed at once
        hal.read()
        assert "valve main reports a fault: command timeout" in hal.faults
    finally:
        hal_bus.shutdown()
        raw.shutdown()


def test_a_valve_that_keeps_its_fault_after_a_reset_latches_it_again_after_reset_ack_s():
    clocks = _Clocks()
    hal, hal_bus, raw = _stamped_bench(clocks)
    try:
        clocks.advance(1.0)
        _valve_status(raw, clocks, 1, 0)
        hal.read()
        hal.reset()
        k = 1
        while clocks.wall - 1_700_000_001.0 < RESET_ACK_S - 0.02:
            clocks.advance(0.010)
            _valve_status(raw, clocks, 1, k)
            k += 1
            hal.read()
            assert not any("valve main" in f for f in hal.faults)
        for _ in range(4):
            clocks.advance(0.010)
            _valve_status(raw, clocks, 1, k)
            k += 1
            hal.read()
        assert "valve main reports a fault: command timeout" in hal.faults
    finally:
        hal_bus.shutdown()
        raw.shutdown()


def test_reset_ack_counts_a_clear_only_from_reports_after_the_reset():
    ack = ResetAck(0.5)
    assert ack.believe("main", 500, faulted=True)  # latched before the reset
    ack.reset(1_000)
    assert not ack.believe("main", 999, faulted=False)  # stamped before: not the clear
    assert not ack.believe("main", 2_000, faulted=True)  # still to take the reset
    assert ack.pending() == ["main"]
    ack.reset(2_500)  # a second reset: no new wait for one still to take the first
    assert ack.believe("main", 1_000 + ack.ack_ns, faulted=True)
    ack.reset(2_600)
    assert not ack.believe("main", 3_000, faulted=False)  # the clear
    assert ack.pending() == []
    assert ack.believe("main", 4_000, faulted=True)  # a new fault
    assert ack.believe("slew", 5_000, faulted=True)  # unseen at the reset: a new fault
    assert not ack.believe("knuckle", 2_000, faulted=True)  # sent before the reset, read after
    assert ack.pending() == ["knuckle"]


def test_reset_ack_waits_only_for_devices_that_reported_a_fault_before_the_reset():
    ack = ResetAck(0.5)
    ack.believe("main", 0, faulted=False)
    ack.reset(1_000)
    assert ack.pending() == []
    assert ack.believe("main", 2_000, faulted=True)  # clear at the reset: a new fault


def test_reset_ack_gives_no_wait_to_a_device_that_did_not_take_the_last_reset():
    ack = ResetAck(0.5)
    ack.believe("main", 0, faulted=True)
    ack.reset(0)
    assert not ack.believe("main", 100_000_000, faulted=True)
    assert ack.believe("main", 500_000_000, faulted=True)  # kept it for ack_s: refused
    ack.reset(600_000_000)
    assert ack.believe("main", 610_000_000, faulted=True)  # no second wait
    assert not ack.believe("main", 620_000_000, faulted=False)  # it took this one
    ack.believe("main", 630_000_000, faulted=True)
    ack.reset(700_000_000)
    assert not ack.believe("main", 710_000_000, faulted=True)  # a wait again


@pytest.mark.parametrize(
    "stamp", [0.0, math.nan, math.inf, -1.0, 1e300, "future"], ids=lambda s: str(s)
)
def test_a_frame_stamp_not_on_the_frame_clock_is_counted_and_taken_as_received_now(stamp):
    clocks = _Clocks()
    hal, hal_bus, raw = _stamped_bench(clocks)
    try:
        clocks.advance(1.0)
        m = MM.encode("Stroke_Main", {"Position": 1.5, "Velocity": 0.0}, 0)
        m.timestamp = clocks.wall + 5.0 if stamp == "future" else stamp
        raw.send(m)
        r = hal.read()  # no exception
        assert hal.untimed_frames == 1 and hal.accepted == 1
        assert r.age_s["main_stroke"] == 0.0
    finally:
        hal_bus.shutdown()
        raw.shutdown()


def test_frames_stamped_by_the_real_clocks_are_fresh():
    """The defaults: time.monotonic_ns for the HAL, time.time for python-can's stamps."""
    name = f"rt{next(_names)}"
    hal_bus = can.Bus(interface="virtual", channel=name)
    raw = can.Bus(interface="virtual", channel=name)
    hal = CanHal(hal_bus)
    try:
        raw.send(MM.encode("Stroke_Main", {"Position": 1.5, "Velocity": 0.0}, 0))
        r = hal.read()
        assert hal.untimed_frames == 0 and 0.0 <= r.age_s["main_stroke"] < 5.0
    finally:
        hal_bus.shutdown()
        raw.shutdown()


# ---- run config ----
@pytest.mark.parametrize(
    ("extra", "key"),
    [
        ({"drives": "main"}, "drives"),
        ({"drives": [1]}, "drives"),
        ({"drives": [True]}, "drives"),
        ({"drives": [["main"]]}, "drives"),
        ({"drives": {"main": 1}}, "drives"),
        ({"drives": ["main", "main"]}, "drives"),
        ({"drives": ["slew"]}, "drives"),
        ({"drives": ["x" * 100_000]}, "drives"),
        ({"drives": ["main"] * 100_000}, "drives"),
        ({"drive_max_rpm": True}, "drive_max_rpm"),
        ({"drive_max_rpm": -1.0}, "drive_max_rpm"),
        ({"drive_max_rpm": math.nan}, "drive_max_rpm"),
        ({"drive_max_rpm": "3000"}, "drive_max_rpm"),
        ({"drive_max_rpm": 7000}, "drive_max_rpm"),
        ({"dc_link_max_v": math.inf}, "dc_link_max_v"),
        ({"dc_link_max_v": 2**2000}, "dc_link_max_v"),
        ({"dc_link_max_v": [800]}, "dc_link_max_v"),
        ({"drive_boot_s": 0}, "drive_boot_s"),
        ({"drive_boot_s": -1e308}, "drive_boot_s"),
    ],
)
def test_hostile_drive_keys_are_refused_naming_the_file_and_key(extra, key):
    with pytest.raises(ConfigError) as err:
        drive_options(Section({"drives": ["main"], **extra}, "run.yaml", "hal.can"))
    assert str(err.value).startswith(f"run.yaml: hal.can.{key}: ")
    assert len(str(err.value)) < 300


@pytest.mark.parametrize("value", [3600, 1e300, -0.1, math.nan, True, "0.5"])
def test_a_reset_ack_that_would_hide_a_fault_for_long_is_refused(value):
    """Found in review: reset_ack_s 3600 hid a persisting valve fault an hour after each
    reset, and 1e300 overflowed into an OverflowError, not a config error."""
    from contracts.hal import HalContext
    from io_drivers import can_hal

    sec = Section(
        {"can": {"interface": "virtual", "channel": "rk", "reset_ack_s": value}}, "run.yaml", "hal"
    )
    with pytest.raises(ConfigError) as err:
        can_hal.from_config(sec, HalContext("hmf1", 0.01))
    assert str(err.value).startswith("run.yaml: hal.can.reset_ack_s: "), str(err.value)


class _NoSendBus(can.BusABC):
    """A bus that takes nothing: every send raises, as a full transmit queue does."""

    def __init__(self) -> None:
        super().__init__(channel="nosend")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("Transmit buffer full")

    def _recv_internal(self, timeout):
        return None, False


def test_a_reset_whose_frames_the_bus_refuses_is_a_fault_naming_them():
    """Found in review: reset() ignored a ValveReset (or a drive's fault reset) the bus
    refused, then waited for devices that never got it: the operator's reset looked taken."""
    hal = CanHal(_NoSendBus(), clock=lambda: 0, drives=DRIVES)
    hal.reset()
    assert "CAN ValveReset not sent" in hal.faults
    assert "CAN fault reset of drive main not sent" in hal.faults


# ---- seeded fuzz: drive frames with the HAL's calls between ----
def _hostile_drive_frame(rnd: random.Random, counters: dict[str, int]) -> can.Message:
    name = rnd.choice([*_DRIVE_MSGS, "Heartbeat_Drive_Main", "Heartbeat_Drive_Knuckle"])
    m = MM.message(name)
    kind = rnd.randrange(8)
    if kind <= 3:  # a valid frame with extreme field values (and a counter game now and then)
        sig = {
            s.name: rnd.choice([s.minimum, s.maximum, 0, (s.minimum + s.maximum) / 2])
            for s in m.signals
            if s.name not in ("AliveCounter", "Checksum")
        }
        sig = {k: (round(v) if k != "DcLinkVoltage" else round(v, 1)) for k, v in sig.items()}
        c = counters.get(name, -1) + rnd.choice([1, 1, 1, 0, 2, 7, -1])
        counters[name] = c
        msg = MM.encode(name, sig, c)
        if kind == 3:  # a replay of the frame, or of one in another format
            msg.is_extended_id = rnd.random() < 0.5
            msg.is_remote_frame = not msg.is_extended_id and rnd.random() < 0.5
        return msg
    data = bytearray(rnd.randbytes(rnd.randrange(0, 9)))
    if kind == 4 and len(data) == 8:
        data[7] = checksum(m.frame_id, data)
    return can.Message(
        arbitration_id=m.frame_id,
        data=bytes(data),
        dlc=rnd.choice([len(data), rnd.randrange(16)]),
        is_extended_id=kind == 5,
        is_error_frame=kind == 6,
        check=False,
    )


@pytest.mark.parametrize("seed", range(6))
def test_seeded_fuzz_of_drive_frames_and_hal_calls_never_raises_and_e_stop_works(seed):
    rnd = random.Random(seed)
    drives = rnd.choice([DRIVES, DriveOptions(names=("main",)), DriveOptions()])
    b = Bench(drives=drives)
    counters: dict[str, int] = {}
    try:
        for _ in range(150):
            for _ in range(rnd.randrange(0, 12)):
                b.raw.send(_hostile_drive_frame(rnd, counters))
            b.t += rnd.choice([0, TICK_NS, TICK_NS, 7 * TICK_NS])
            b.hal.read()
            op = rnd.randrange(10)
            if op == 0:
                b.hal.reset()
            elif op == 1:
                b.hal.safe_state()
            else:
                u = rnd.choice([0.3, -1.0, 5.0, math.nan, math.inf])
                b.hal.write({"main": u, "knuckle": -u, "lh_main": rnd.choice([0.0, 1.0])})
            assert len(list(b.hal.faults)) <= 16
            for d in b.hal.drive_state.values():
                assert math.isnan(d.dc_link_v) or 0.0 <= d.dc_link_v <= 1000.0
        b.sent()
        b.hal.safe_state()  # the e-stop, after all of it
        frames = b.sent()
        for a in drives.names:
            assert frames[f"DriveCmd_{a.capitalize()}"][-1]["ControlWord"] == CW_SHUTDOWN
        assert all(s[-1]["Mode"] == 0 for n, s in frames.items() if n.startswith("ValveCmd"))
        c = b.hal.counters()  # (reset() clears error_frames)
        assert c["accepted"] + c["rejected"] <= c["frames"]
    finally:
        b.close()


# ---- Zenoh: the HAL's message path against hostile drive reports ----
_GOOD_DRIVE = {
    "status_word": 0x13,
    "speed_rpm": 0.0,
    "torque": 1.0,
    "dc_link_v": 565.0,
    "fault": 0,
    "lh_open": False,
}


@pytest.fixture(scope="module")
def zhal():
    pytest.importorskip("zenoh")
    from test_zenoh_hal_safety import open_hal

    node, hal = open_hal(f"zatk{next(_names)}", stale_periods=1e6, drives=DRIVES)
    yield hal
    hal.close()
    node.close()


def _zmsg(hal, drives, **extra) -> bytes:
    from test_zenoh_hal_safety import message

    return json.dumps({**message(hal._last_seq + 1), "drives": drives, **extra}).encode()


class _Sample:
    def __init__(self, raw: bytes) -> None:
        import zenoh

        self.payload = zenoh.ZBytes(raw)


def test_zenoh_an_enormous_sensor_message_is_refused_unread(zhal):
    """Found: a 50 MB sensor message (a drive name of 50 MB) was copied and parsed in the
    loop's read(), tens of milliseconds of a 10 ms tick."""
    hal = zhal
    before = hal.rejected
    big = _zmsg(hal, {"main": _GOOD_DRIVE, "knuckle": _GOOD_DRIVE, "m" * 5_000_000: _GOOD_DRIVE})
    assert hal._take_sample(_Sample(big), hal._last_seq_ns + 1) is False
    assert hal.rejected == before + 1
    assert hal.health()["main_stroke"].reasons["too_large"] == 1
    ok = _zmsg(hal, {"main": _GOOD_DRIVE, "knuckle": _GOOD_DRIVE})
    assert hal._take_sample(_Sample(ok), hal._last_seq_ns + 1)


@pytest.mark.parametrize(
    "drives",
    [
        {"main": {**_GOOD_DRIVE, "dc_link_v": "NaN"}, "knuckle": _GOOD_DRIVE},
        {"main": {**_GOOD_DRIVE, "speed_rpm": "inf"}, "knuckle": _GOOD_DRIVE},
        {"main": {**_GOOD_DRIVE, "torque": 1e999}, "knuckle": _GOOD_DRIVE},
        {"main": {**_GOOD_DRIVE, "status_word": -1}, "knuckle": _GOOD_DRIVE},
        {"main": {**_GOOD_DRIVE, "lh_open": 1}, "knuckle": _GOOD_DRIVE},
        {"main": {**_GOOD_DRIVE, "fault": True}, "knuckle": _GOOD_DRIVE},
        {"main": {**_GOOD_DRIVE, "x": 1}, "knuckle": _GOOD_DRIVE},
        {"main": [_GOOD_DRIVE], "knuckle": _GOOD_DRIVE},
        {"main": _GOOD_DRIVE, "knuckle": _GOOD_DRIVE, "a": _GOOD_DRIVE, "b": 1, "c": 2},
        {"": _GOOD_DRIVE},
        [_GOOD_DRIVE, _GOOD_DRIVE],
        "main",
        {"main": {"main": {"main": {}}}},
    ],
)
def test_zenoh_hostile_drive_reports_are_refused_whole(zhal, drives):
    hal = zhal
    hal.faults.clear()
    before, state = hal.rejected, dict(hal.drive_state)
    assert hal._take(_zmsg(hal, drives), hal._last_seq_ns + 1) is False
    assert hal.rejected == before + 1 and hal.drive_state == state and not hal.faults


def test_zenoh_deep_nesting_in_drives_is_refused(zhal):
    hal = zhal
    raw = _zmsg(hal, None).replace(b'"drives": null', b'"drives": ' + b"[" * 5000 + b"]" * 5000)
    assert hal._take(raw, hal._last_seq_ns + 1) is False


def test_zenoh_a_drive_that_operates_while_commanded_off_is_a_fault(zhal):
    hal = zhal
    hal.reset()
    live = {**_GOOD_DRIVE, "status_word": 0x17 | SW_OPERATION_ENABLED, "lh_open": True}
    both = {"main": live, "knuckle": _GOOD_DRIVE}
    hal.write({"main": 0.2, "lh_main": 1.0})
    for _ in range(20):  # commanded on: operating is right
        assert hal._take(_zmsg(hal, both), hal._last_seq_ns + 1)
    assert not hal.faults, list(hal.faults)
    hal.safe_state()
    for _ in range(round(DRIVE_OFF_GRACE_S / hal.period_s)):
        hal._take(_zmsg(hal, both), hal._last_seq_ns + 1)
    assert not hal.faults
    hal._take(_zmsg(hal, both), hal._last_seq_ns + 1)
    assert "drive main operates although commanded off" in hal.faults
    assert "drive main: load-holding poppets open, commanded shut" in hal.faults
    assert not any("knuckle" in f for f in hal.faults)
    hal.reset()


def test_zenoh_the_first_reset_of_a_drive_fault_is_not_refused_by_samples_taken_before_it(zhal):
    """Known defect: in real time the messages after a reset were sampled before the node
    took it; the first of them latched the cleared drive fault again, so the first reset of
    a drive fault was always refused. Now a drive's fault is believed again once it reported
    clear, or kept it for RESET_ACK_S."""
    hal = zhal
    faulted = {"main": {**_GOOD_DRIVE, "fault": 4, "status_word": 0x08}, "knuckle": _GOOD_DRIVE}
    clear = {"main": _GOOD_DRIVE, "knuckle": _GOOD_DRIVE}
    t = time.monotonic_ns()
    assert hal._take(_zmsg(hal, faulted), t)
    assert "drive main: drive fault" in hal.faults
    hal.reset()
    t0 = time.monotonic_ns()
    for k in range(1, 5):  # sampled before the node took the reset
        assert hal._take(_zmsg(hal, faulted), t0 + k * 10_000_000)
    assert not hal.faults, list(hal.faults)
    assert hal._take(_zmsg(hal, clear), t0 + 50_000_000)  # it took it
    assert hal._take(_zmsg(hal, faulted), t0 + 60_000_000)  # a new fault: at once
    assert "drive main: drive fault" in hal.faults
    hal.reset()
    t1 = time.monotonic_ns()
    wait = round(RESET_ACK_S * 1e9)
    assert hal._take(_zmsg(hal, faulted), t1 + wait // 2)
    assert not hal.faults
    assert hal._take(_zmsg(hal, faulted), t1 + wait)  # kept it: the reset did not take
    assert "drive main: drive fault" in hal.faults
    assert hal._take(_zmsg(hal, clear), t1 + wait + 10_000_000)
    hal.reset()


def test_zenoh_drive_reports_on_a_hal_without_drives_are_a_fault():
    pytest.importorskip("zenoh")
    from test_zenoh_hal_safety import open_hal

    node, hal = open_hal(f"zatk{next(_names)}", stale_periods=1e6)
    try:
        hal.faults.clear()
        assert hal._take(_zmsg(hal, {"main": _GOOD_DRIVE}), hal._last_seq_ns + 1)
        assert "drive main is on the bus but not in this HAL's drives" in hal.faults
    finally:
        hal.close()
        node.close()


@pytest.mark.parametrize("seed", range(3))
def test_zenoh_seeded_fuzz_of_drive_reports_never_raises(zhal, seed):
    rnd = random.Random(seed)
    hal = zhal
    values = [0, -1, 0xFFFF, 70000, 1e5, -1e5, 1e6, 0.5, True, None, "NaN", "x", [], {}]
    keys = ["main", "knuckle", "slew", "", "m" * 64, "m" * 65]
    for _ in range(200):
        drives = {}
        for k in rnd.sample(keys, rnd.randrange(0, 4)):
            rep = dict(_GOOD_DRIVE)
            for f in rnd.sample([*_GOOD_DRIVE, "extra"], rnd.randrange(0, 3)):
                rep[f] = rnd.choice(values)
            if rnd.random() < 0.1:
                rep.pop("fault")
            drives[k] = rep
        raw = _zmsg(hal, drives if rnd.random() < 0.9 else rnd.choice(values))
        hal._take(raw, hal._last_seq_ns + 1)  # no exception
        op = rnd.randrange(6)
        if op == 0:
            hal.reset()
        elif op == 1:
            hal.safe_state()
        else:
            hal.write({"main": rnd.choice([0.1, math.nan]), "lh_main": rnd.choice([0, 1])})
        assert len(list(hal.faults)) <= 16
        for st in hal.drive_state.values():
            assert st is None or 0 <= st.status_word <= 0xFFFF
    hal.reset()


def test_the_emulated_drive_reports_a_diverged_plant_without_raising():
    """Found: a drive status of NaN (a diverging plant) raised ValueError from round() in
    the emulated drive's tick; it now reports 0."""
    from plant_emulator.can_face import CanDevices
    from plant_emulator.model import CraneEmulator
    from plant_emulator.params import load_emulator

    emu = CraneEmulator(load_emulator("eha"))
    name = f"nan{next(_names)}"
    dev_bus = can.Bus(interface="virtual", channel=name)
    raw = can.Bus(interface="virtual", channel=name)
    t = [0]
    dev = CanDevices(emu, dev_bus, clock=lambda: t[0], boot_delay_s=0.0)
    nan = dict.fromkeys(("speed_rpm", "torque", "dc_link_v"), math.nan)
    real = emu.drive_status
    emu.drive_status = lambda a: {**real(a), **nan}
    try:
        for _ in range(4):
            t[0] += TICK_NS
            dev.tick()  # no exception
        got = {}
        while (m := raw.recv(timeout=0.0)) is not None:
            n, sig = MM.decode(m)
            got[n] = sig
        assert got["DriveStatus_Main"]["ActualVelocity"] == 0
        assert got["DriveStatus2_Main"]["DcLinkVoltage"] == 0
    finally:
        dev_bus.shutdown()
        raw.shutdown()
