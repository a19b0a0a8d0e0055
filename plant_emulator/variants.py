"""Seeded random variants of a plant, for the robustness survey (``crane reproduce --plants N``).

A variant is the base plant's mapping (a plant file with its base merged,
``params._plant_data``) with these parameters drawn anew, each within its stated range:

- payload mass: uniform in PAYLOAD_RANGE, 25-581 kg: within the 0-581 kg ``CraneEmulator``'s
  stability check covers (a mass outside it is refused at reset), from a hook's 25 kg (with no
  mass there is no swing to judge and nothing for the kicked-payload run to kick);
- per cylinder (slew, main, knuckle, telescope): the valve's Qmax x0.85-1.15, each piston area
  (a, b) x0.95-1.05 on its own (so the area ratio moves too), each deadband (out, in) shifted
  by -0.03..+0.03, the Coulomb friction x0.5-2 (log-uniform: halving is as likely as doubling);
- oil temperature ``oil.temperature_c``: uniform 20-70 C, where the base plant has that key (a
  plant model without it has no temperature to vary; the variant then says so).

A variant whose draw stiffens the plant past what its integration step allows (the
emulator's stability check: h <= factor / omega_max) gets the largest step tick / n that
passes, and says so (``drawn["step_s"]``): the numerics follow the plant, its physics stays
as drawn.

Variant ``i`` of seed ``s`` draws from its own generator ``default_rng([s, i])``, so it is the
same whatever the number of variants asked for. Every variant is validated by
``params_from_mapping`` as it is made, so a range that leaves what the plant accepts fails
here, naming the variant, not in the middle of a survey.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant_emulator.model import CraneEmulator
from plant_emulator.params import (
    DEFAULT_EMULATOR,
    EmulatorParams,
    _plant_data,
    params_from_mapping,
    resolve_plant,
)

PAYLOAD_RANGE = (25.0, 581.0)  # kg, within CraneEmulator's default payload_range (a test checks)
QMAX_FACTOR = (0.85, 1.15)
AREA_FACTOR = (0.95, 1.05)
DEADBAND_SHIFT = (-0.03, 0.03)
COULOMB_FACTOR = (0.5, 2.0)  # log-uniform
OIL_TEMPERATURE_C = (20.0, 70.0)
CYLINDERS = ("slew", "main", "knuckle", "telescope")

# the ranges as the report states them
RANGES: dict[str, dict] = {
    "payload_kg": {"range": PAYLOAD_RANGE, "draw": "uniform"},
    "qmax_factor": {"range": QMAX_FACTOR, "draw": "uniform, per valve"},
    "area_factor": {"range": AREA_FACTOR, "draw": "uniform, per cylinder and side"},
    "deadband_shift": {"range": DEADBAND_SHIFT, "draw": "uniform, per valve and direction"},
    "coulomb_factor": {"range": COULOMB_FACTOR, "draw": "log-uniform, per cylinder"},
    "oil_temperature_c": {
        "range": OIL_TEMPERATURE_C,
        "draw": "uniform, where the base plant has oil.temperature_c",
    },
}


@dataclass(frozen=True)
class Variant:
    index: int
    seed: int
    data: dict  # the plant mapping, ready for params_from_mapping
    origin: str  # names the variant in errors
    path: Path  # the base plant's file: where its relative crane file is found
    drawn: dict  # what was drawn, by the RANGES names (cylinders: per cylinder)

    @property
    def name(self) -> str:
        return f"variant-{self.seed}-{self.index}"

    @property
    def payload_mass(self) -> float:
        return float(self.data["payload"]["mass"])

    def params(self) -> EmulatorParams:
        """The variant validated (a fresh copy of its mapping, so the variant stays as drawn)."""
        return params_from_mapping(copy.deepcopy(self.data), self.origin, self.path)


def _draw(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi))


def make_variant(
    base: dict, seed: int, index: int, *, origin: str = "base plant", path: Path | None = None
) -> Variant:
    """Variant ``index`` of ``seed`` on the plant mapping ``base`` (left unchanged)."""
    rng = np.random.default_rng([seed, index])
    data = copy.deepcopy(base)
    drawn: dict = {"payload_kg": round(_draw(rng, PAYLOAD_RANGE), 1), "cylinders": {}}
    data["payload"]["mass"] = drawn["payload_kg"]
    lo, hi = (math.log(f) for f in COULOMB_FACTOR)
    for name in CYLINDERS:
        c = data["cylinders"][name]
        d = {
            "qmax_factor": _draw(rng, QMAX_FACTOR),
            "area_a_factor": _draw(rng, AREA_FACTOR),
            "area_b_factor": _draw(rng, AREA_FACTOR),
            "deadband_out_shift": _draw(rng, DEADBAND_SHIFT),
            "deadband_in_shift": _draw(rng, DEADBAND_SHIFT),
            "coulomb_factor": math.exp(rng.uniform(lo, hi)),
        }
        c["qmax_lpm"] = c["qmax_lpm"] * d["qmax_factor"]
        c["area_a"] = c["area_a"] * d["area_a_factor"]
        c["area_b"] = c["area_b"] * d["area_b_factor"]
        c["deadband_out"] = c["deadband_out"] + d["deadband_out_shift"]
        c["deadband_in"] = c["deadband_in"] + d["deadband_in_shift"]
        c["coulomb"] = c["coulomb"] * d["coulomb_factor"]
        drawn["cylinders"][name] = {k: round(v, 4) for k, v in d.items()}
    # drawn last, so whether the base has the key changes no other draw
    oil = data.get("oil", {})
    if "temperature_c" in oil:
        drawn["oil_temperature_c"] = round(_draw(rng, OIL_TEMPERATURE_C), 1)
        oil["temperature_c"] = drawn["oil_temperature_c"]
    else:
        drawn["oil_temperature_c"] = None
    name = f"plant variant {index} of seed {seed} on {origin}"
    where = Path(path) if path is not None else DEFAULT_EMULATOR
    # refused here, naming the variant, if a draw left what the plant accepts
    drawn["step_s"] = fit_step(data, name, where)
    return Variant(index=index, seed=seed, data=data, origin=name, path=where, drawn=drawn)


def fit_step(data: dict, origin: str, path: Path) -> float:
    """The plant's integration step if the stability check accepts it, else the largest
    tick / n it does (``data["numerics"]["step_s"]`` set to it); the step in use. Validates
    the mapping (errors name ``origin``)."""
    p = params_from_mapping(copy.deepcopy(data), origin, path)
    # any step small enough for the stiffest mode: only omega_max is read from it
    omega = CraneEmulator(p, step_s=p.tick_s / 1000).omega_max
    limit = p.stability_factor / omega
    if p.step_s <= limit:
        return p.step_s
    step = p.tick_s / math.ceil(p.tick_s / limit)
    data["numerics"]["step_s"] = step
    return step


def make_variants(n: int, seed: int, base_plant: str | Path = "nominal") -> list[Variant]:
    """``n`` seeded variants of a plant (a name in config/emulator/ or a file)."""
    if n < 1:
        raise ValueError(f"the number of plant variants must be >= 1, got {n}")
    path = resolve_plant(base_plant)
    base, origin = _plant_data(path)
    return [make_variant(base, seed, i, origin=origin, path=path) for i in range(n)]
