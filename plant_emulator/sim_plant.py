"""The emulator as an in-process plant for the simulated-clock loop (runtime.apps.sim).

Maps the chain's input signals to sensor channels and the chain's valve outputs to the
emulator's command vector, so the same controller chain runs against the physical model.
"""

from __future__ import annotations

from collections.abc import Sequence

from contracts.signals import SIGNAL_CHANNELS
from plant_emulator.model import COMMANDS, CraneEmulator


class EmulatorPlant:
    """``read()`` gives the chain inputs from the newest sensor sample; ``step(u)`` one tick."""

    def __init__(self, emu: CraneEmulator, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        unknown = [s for s in inputs if s not in SIGNAL_CHANNELS]
        if unknown:
            raise ValueError(f"no sensor channel for chain inputs {unknown}")
        self.emu = emu
        self._channels = [SIGNAL_CHANNELS[s] for s in inputs]
        self._out_index = []
        for name in outputs:
            actuator = name.removeprefix("u_")
            if actuator not in COMMANDS:
                raise ValueError(f"chain output {name!r} drives no valve ({', '.join(COMMANDS)})")
            self._out_index.append(COMMANDS.index(actuator))
        self._cmd = [0.0] * len(COMMANDS)
        sample, self.truth = emu.step(self._cmd)  # one tick at rest gives the first sample
        self._values = [sample.values[c] for c in self._channels]
        self.truths = []

    def read(self) -> list[float]:
        return self._values

    def step(self, outputs: Sequence[float]) -> None:
        for j, i in enumerate(self._out_index):
            self._cmd[i] = outputs[j]
        sample, self.truth = self.emu.step(self._cmd)
        self.truths.append(self.truth)
        v = sample.values
        self._values = [v[c] for c in self._channels]
