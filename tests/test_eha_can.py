"""The EHA servo drives on CAN (contracts/crane.dbc DriveCmd / DriveStatus / DriveStatus2):
the frames' codec, and the emulated drives of the CAN face: enable and speed, the
load-holding bit, the command watchdog (as the valves'), fault reset, an overspeed request."""

from __future__ import annotations

import itertools

import can
import pytest
from cantools.database.errors import EncodeError

from contracts.can_frames import (
    CW_FAULT_RESET,
    CW_LOAD_HOLDING_OPEN,
    CW_OPERATE,
    DRIVE_FAULT_CODES,
    SW_FAULT,
    SW_LH_OPEN,
    SW_OPERATION_ENABLED,
    FrameError,
    MessageMap,
)
from plant_emulator.can_face import CanDevices
from plant_emulator.model import CraneEmulator
from plant_emulator.params import load_emulator

MM = MessageMap()
_names = itertools.count()


def test_drive_frames_round_trip_and_refuse_what_is_out_of_range():
    m = MM.encode("DriveCmd_Knuckle", {"TargetVelocity": -1234, "ControlWord": CW_OPERATE}, 5)
    assert m.arbitration_id == 0x221 and len(m.data) == 8
    name, sig = MM.decode(m)
    assert name == "DriveCmd_Knuckle" and sig["TargetVelocity"] == -1234
    assert sig["ControlWord"] == CW_OPERATE and sig["AliveCounter"] == 5
    with pytest.raises((ValueError, EncodeError)):
        MM.encode("DriveCmd_Main", {"TargetVelocity": 7000, "ControlWord": 0})
    bad = bytearray(m.data)
    bad[0] ^= 0xFF  # a flipped byte: the checksum refuses it
    with pytest.raises(FrameError, match="checksum"):
        MM.decode(can.Message(arbitration_id=0x221, data=bad, is_extended_id=False))
    st = MM.encode(
        "DriveStatus2_Main", {"DcLinkVoltage": 565.0, "FaultCode": 3, "LoadHolding": 3}, 1
    )
    assert MM.decode(st)[1]["DcLinkVoltage"] == pytest.approx(565.0)
    assert DRIVE_FAULT_CODES[3] == "DC-link overvoltage"


class Bench:
    """The eha plant's CAN devices and a controller node on one virtual bus, logical time."""

    def __init__(self) -> None:
        name = f"eha{next(_names)}"
        self.t = 0
        self.dev_bus = can.Bus(interface="virtual", channel=name)
        self.ctl = can.Bus(interface="virtual", channel=name)
        emu = CraneEmulator(load_emulator("eha"))
        emu.reset(pose={"main": 1.35, "knuckle": 1.6, "telescope": 2.0}, payload_mass=200.0)
        self.emu = emu
        self.dev = CanDevices(emu, self.dev_bus, clock=lambda: self.t, boot_delay_s=0.05)
        self.counter = 0
        self.status: dict[str, dict] = {}

    def tick(self, commands: dict[str, tuple[float, int]] | None = None) -> None:
        for sec, (rpm, cw) in (commands or {}).items():
            self.ctl.send(
                MM.encode(
                    f"DriveCmd_{sec}", {"TargetVelocity": rpm, "ControlWord": cw}, self.counter
                )
            )
        if commands:
            self.counter += 1
        self.dev.tick()
        self.t += 10_000_000
        while (msg := self.ctl.recv(timeout=0.0)) is not None:
            if msg.arbitration_id in (0x2A0, 0x2A1, 0x2A8, 0x2A9):
                name, sig = MM.decode(msg)
                self.status.setdefault(name, {}).update(sig)

    def close(self) -> None:
        self.dev_bus.shutdown()
        self.ctl.shutdown()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def test_the_emulated_drive_runs_opens_its_poppets_and_reports(bench):
    for _ in range(10):  # boot
        bench.tick()
    run = CW_OPERATE | CW_LOAD_HOLDING_OPEN
    x0 = bench.emu.truth().actuators["main"]
    for _ in range(60):
        bench.tick({"Main": (1000, run), "Knuckle": (0, CW_OPERATE)})
    st, st2 = bench.status["DriveStatus_Main"], bench.status["DriveStatus2_Main"]
    assert st["StatusWord"] & SW_OPERATION_ENABLED and st["StatusWord"] & SW_LH_OPEN
    assert st["ActualVelocity"] == pytest.approx(1000, abs=5)
    assert st2["LoadHolding"] == 3 and st2["FaultCode"] == 0
    assert st2["DcLinkVoltage"] == pytest.approx(565.0)
    assert bench.emu.truth().actuators["main"] - x0 > 5e-3  # 1000 rpm: about 15 mm/s out
    k = bench.status["DriveStatus_Knuckle"]
    assert k["StatusWord"] & SW_OPERATION_ENABLED and not k["StatusWord"] & SW_LH_OPEN
    assert bench.status["DriveStatus2_Knuckle"]["LoadHolding"] == 0


def test_a_silent_controller_trips_the_drive_watchdog_and_the_load_holds(bench):
    for _ in range(10):
        bench.tick()
    run = CW_OPERATE | CW_LOAD_HOLDING_OPEN
    for _ in range(30):
        bench.tick({"Main": (800, run), "Knuckle": (0, CW_OPERATE)})
    for _ in range(30):  # commands stop: past the 0.1 s watchdog
        bench.tick()
    st, st2 = bench.status["DriveStatus_Main"], bench.status["DriveStatus2_Main"]
    assert st["StatusWord"] & SW_FAULT and not st["StatusWord"] & SW_OPERATION_ENABLED
    assert st2["FaultCode"] == 7 and st2["LoadHolding"] == 0
    assert bench.dev.status()["drive_main"]["timeouts"] == 1
    x0 = bench.emu.truth().actuators["main"]
    for _ in range(100):
        bench.tick({"Main": (800, run)})  # commands again: the latched fault still holds
    assert abs(bench.emu.truth().actuators["main"] - x0) < 1e-3
    assert bench.status["DriveStatus2_Main"]["FaultCode"] == 7
    bench.tick({"Main": (0, CW_FAULT_RESET)})  # fault reset (rising edge of bit 7)
    for _ in range(5):
        bench.tick({"Main": (0, 0)})
    assert bench.status["DriveStatus2_Main"]["FaultCode"] == 0
    assert not bench.status["DriveStatus_Main"]["StatusWord"] & SW_FAULT


def test_an_overspeed_request_is_refused_with_a_fault(bench):
    for _ in range(10):
        bench.tick()
    for _ in range(5):
        bench.tick({"Main": (4000, CW_OPERATE | CW_LOAD_HOLDING_OPEN)})  # above 3000 rpm
    assert bench.status["DriveStatus2_Main"]["FaultCode"] == 1
    assert bench.status["DriveStatus_Main"]["StatusWord"] & SW_FAULT
    assert bench.status["DriveStatus2_Main"]["LoadHolding"] == 0


def test_a_bad_drive_command_is_counted_and_ignored(bench):
    for _ in range(10):
        bench.tick()
    good = MM.encode("DriveCmd_Main", {"TargetVelocity": 2000, "ControlWord": CW_OPERATE}, 0)
    bad = can.Message(
        arbitration_id=0x220,
        data=bytes(good.data[:7]) + bytes([good.data[7] ^ 0x01]),
        is_extended_id=False,
    )
    short = can.Message(arbitration_id=0x220, data=good.data[:4], is_extended_id=False)
    for m in (bad, short):
        bench.ctl.send(m)
    bench.tick()  # no exception; neither frame moved the drive
    d = bench.dev.drives["main"]
    assert d.rejected == 2 and d.commands == 0 and d.rpm == 0.0
    assert not bench.status["DriveStatus_Main"]["StatusWord"] & SW_OPERATION_ENABLED
