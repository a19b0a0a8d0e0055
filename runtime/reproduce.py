"""`make reproduce`: the seed's scenarios on the emulator, next to the seed's figures.

Each scenario runs the real chain against the same emulator every other test uses (lockstep,
in process), prints the seed's figure, ours, and pass or fail against the "reproduced" column
of TARGETS.md, and writes its run folders under runs/reproduce/ (telemetry for `crane plot`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from config import CONFIG_DIR
from plant_emulator.model import CraneEmulator
from plant_emulator.params import load_emulator
from plant_emulator.sim_plant import EmulatorPlant
from runtime.chain import load_controller
from runtime.sim import SimResult

START = {"slew": 0.0, "main": 1.30, "knuckle": 1.75, "telescope": 2.0}


@dataclasses.dataclass
class Row:
    scenario: str
    seed: str
    ours: str
    passed: bool


def knuckle_cycles(n: int) -> list[list[float]]:
    """Paper B style: the knuckle cylinder back and forth, slew and main still."""
    pts = []
    for _ in range(n):
        pts += [[0.0, 1.30, 1.95], [0.0, 1.30, 1.25]]
    return pts


def simulate(controller: str, points, mismatch: dict | None = None, payload: float = 0.0):
    """One lockstep run; ``mismatch`` scales emulator cylinder parameters (name -> factors)."""
    params = load_emulator()
    for cyl, factors in (mismatch or {}).items():
        c = params.cylinder(cyl)
        for attr, f in factors.items():
            setattr(c, attr, getattr(c, attr) * f)
    emu = CraneEmulator(params)
    emu.reset(pose=START, payload_mass=payload)
    cfg = load_controller(CONFIG_DIR / "controllers" / f"{controller}.yaml")
    plant = EmulatorPlant(emu, cfg.inputs, cfg.outputs)
    from runtime.clock import SimulatedClock
    from runtime.loop import ControlLoop
    from runtime.sim import _PlantIO, run_until_path_done

    loop = ControlLoop(cfg, _PlantIO(plant), SimulatedClock(), profile=False)
    reply = loop.submit("path_start", points=points)
    log = run_until_path_done(loop, reply, settle_s=1.0, max_s=3600)
    return log.result(cfg.ts, loop.scheduler.timing.overruns, loop.fault), loop.chain, params


def rms_after(res: SimResult, axis: str, fraction: float) -> float:
    """RMS position error over the last ``fraction`` of the run (after convergence)."""
    e = res[f"path.x_ref_{axis}"] - res[f"x_{axis}"]
    tail = e[int(len(e) * (1 - fraction)) :]
    return float(np.sqrt(np.mean(tail**2)))


def b1(cycles: int = 22) -> Row:
    pts = knuckle_cycles(cycles)
    fixed, _, _ = simulate("path_p_ff", pts)
    mit, chain, _ = simulate("adaptive_mit", pts)
    f, m = rms_after(fixed, "knuckle", 0.2), rms_after(mit, "knuckle", 0.2)
    z = chain.block("aff_knuckle").gains()
    return Row(
        "B1 adaptive FF (MIT), ideal model",
        "1.6 mm vs 2.1 mm fixed (-23 %)",
        f"{m * 1e3:.2f} mm vs {f * 1e3:.2f} mm fixed ({100 * (m / f - 1):+.0f} %); "
        f"z+ {z['z_out']:.1f}, z- {z['z_in']:.1f}",
        m < f,
    )


# the valve delivers 20 % more flow and the piston area is 20 % smaller than the controller's
# model (crane file kff = A / Qmax): the fixed gain overdrives, and the two directions are off
# by different factors (out 0.8 / 1.2, in 1 / 1.2), so the ratio z- / z+ has to change
B2_MISMATCH = {"knuckle": {"qmax": 1.2, "area_a": 0.8}}


def b2(cycles: int = 22) -> Row:
    pts = knuckle_cycles(cycles)
    fixed, _, _ = simulate("path_p_ff", pts, B2_MISMATCH)
    mit, chain, _ = simulate("adaptive_mit", pts, B2_MISMATCH)
    ss, _, _ = simulate("adaptive_sign_sign", pts, B2_MISMATCH)
    f, m, s = (rms_after(r, "knuckle", 0.2) for r in (fixed, mit, ss))
    z = chain.block("aff_knuckle").gains()
    model = load_controller(CONFIG_DIR / "controllers" / "path_p_ff.yaml").crane.actuators[
        "knuckle"
    ]
    area_ratio = model.kff_in / model.kff_out  # the controller model's A_b / A_a
    ratio = z["z_in"] / z["z_out"]
    ok = m <= 0.3 * f and abs(ratio / area_ratio - 1) > 0.05
    return Row(
        "B2 adaptive FF, model off by 20 %",
        "5.2 MIT / 5.3 sign-sign vs 24.9 mm fixed (-80 %)",
        f"{m * 1e3:.2f} MIT / {s * 1e3:.2f} sign-sign vs {f * 1e3:.2f} mm fixed "
        f"({100 * (m / f - 1):+.0f} %); "
        f"z-/z+ {ratio:.3f} vs model area ratio {area_ratio:.3f}",
        ok,
    )


SCENARIOS = {"B1": b1, "B2": b2}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crane reproduce", description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help=f"subset of {', '.join(SCENARIOS)}")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    names = args.scenarios or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        print(
            f"crane reproduce: unknown scenario {unknown} (known: {', '.join(SCENARIOS)})",
            file=sys.stderr,
        )
        return 2
    rows = [SCENARIOS[n]() for n in names]
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in rows], indent=2))
    else:
        print(f"{'scenario':<36} {'the seed':<48} {'ours':<70} result")
        for r in rows:
            print(f"{r.scenario:<36} {r.seed:<48} {r.ours:<70} {'PASS' if r.passed else 'FAIL'}")
    Path("runs/reproduce").mkdir(parents=True, exist_ok=True)
    Path("runs/reproduce/results.json").write_text(
        json.dumps([dataclasses.asdict(r) for r in rows], indent=2)
    )
    return 0 if all(r.passed for r in rows) else 1
