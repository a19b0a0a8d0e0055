"""The HAL on the emulator in the same process (sim mode): each write advances one tick.

Used with the simulated clock: the loop reads, computes, writes, and the write runs the plant
for exactly one controller period, so the run is lockstep and reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from config import Section
from contracts.emulator import CHANNELS
from contracts.hal import ChannelHealth, Faults, HalContext, Quality, Reading
from contracts.signals import VALVES, check_pose
from plant_emulator.model import CraneEmulator
from plant_emulator.params import DEFAULT_EMULATOR, load_emulator
from plant_emulator.sensors import SensorSample


class SimHal:
    def __init__(self, emu: CraneEmulator) -> None:
        self.emu = emu
        self.channels = CHANNELS
        self.faults = Faults()  # nothing here fails on its own; bounded like every HAL's
        self._health = {ch: ChannelHealth(period_s=emu.params.tick_s) for ch in CHANNELS}
        self._cmd = [0.0] * len(VALVES)
        self._disabled = False
        self._steps = 0
        self.sample, self.truth = emu.step(self._cmd)  # one tick at rest: the first sample

    def read(self) -> Reading:
        s: SensorSample = self.sample
        q = {ch: Quality.OK if s.valid[ch] else Quality.MISSING for ch in CHANNELS}
        for ch in CHANNELS:
            self._health[ch].received += 1
        return Reading(dict(s.values), dict.fromkeys(CHANNELS, 0.0), q)

    def write(self, commands: Mapping[str, float]) -> None:
        for i, v in enumerate(VALVES):
            u = float(commands.get(v, 0.0))
            ok = math.isfinite(u) and not self._disabled
            self._cmd[i] = min(max(u, -1.0), 1.0) if ok else 0.0
        self.sample, self.truth = self.emu.step(self._cmd)
        self._steps += 1

    def safe_state(self) -> None:
        """Every valve neutral now (the plant's next tick holds them) and until ``reset()``."""
        self._disabled = True
        self._cmd = [0.0] * len(VALVES)

    def reset(self) -> None:
        self.faults.clear()
        self._disabled = False

    def health(self) -> dict[str, ChannelHealth]:
        return self._health

    def counters(self) -> dict[str, int]:
        return {"steps": self._steps}

    def close(self) -> None:
        pass


def from_config(sec: Section, ctx: HalContext) -> SimHal:
    """The ``sim`` backend: the emulator in this process, from the ``hal:`` section."""
    s = sec.section("sim") if sec.has("sim") else Section({}, sec.file, f"{sec.key}.sim")
    s.reject_unknown(("emulator", "payload_mass", "wire_length", "pose", "seed"))
    pose = s.raw("pose", None)
    if pose is not None:
        try:  # the shape first: building the emulator takes a while
            check_pose(pose)
        except ValueError as exc:
            raise s.error("pose", str(exc)) from None
    payload_mass = s.number("payload_mass", None, lo=0.0) if s.has("payload_mass") else None
    wire_length = s.number("wire_length", None, lo=0.0) if s.has("wire_length") else None
    seed = s.integer("seed", None) if s.has("seed") else None
    emu = CraneEmulator(load_emulator(s.string("emulator", str(DEFAULT_EMULATOR))))
    try:
        emu.reset(pose=pose, payload_mass=payload_mass, wire_length=wire_length, seed=seed)
    except ValueError as exc:
        raise s.error("pose", str(exc)) from None
    return SimHal(emu)
