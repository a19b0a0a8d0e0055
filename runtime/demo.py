"""`crane demo`: the best end-to-end run that exists, and what it shows.

The 3-actuator point-to-point path of config/paths/demo.yaml (Paper A style) through the real
control chain (trapezoidal path generator, P + velocity feedforward, continuous deadband
compensation) on the scheduler with the simulated clock, against the physical HMF 2020K4
emulator in the same process (hydraulics, counterbalance valves, linkages, flexibility and a
62.5 kg payload on a 2 m wire), reading its noisy, quantised sensors. It prints the tracking
summary and checks row A1 of TARGETS.md.
"""

from __future__ import annotations

import time

import numpy as np

from config import CONFIG_DIR
from plant_emulator.model import CraneEmulator
from plant_emulator.sim_plant import EmulatorPlant
from runtime.chain import load_controller
from runtime.paths import load_path
from runtime.sim import run_path, tracking_summary

AXES = ("slew", "main", "knuckle")
START = {"slew": 0.0, "main": 1.30, "knuckle": 1.90, "telescope": 2.0}


def main() -> int:
    cfg = load_controller(CONFIG_DIR / "controllers" / "path_p_ff.yaml")
    spec = load_path(CONFIG_DIR / "paths" / "demo.yaml", cfg.crane, AXES)
    points = spec.resolve([START[a] for a in AXES])
    t0 = time.perf_counter()
    emu = CraneEmulator()
    emu.reset(pose=START, payload_mass=62.5, wire_length=2.0)
    plant = EmulatorPlant(emu, cfg.inputs, cfg.outputs)
    result = run_path(cfg, plant, points, spec.speeds)
    wall = time.perf_counter() - t0
    s = tracking_summary(result, AXES)
    print(f"crane demo: path {spec.name!r} ({len(points)} points), controller {cfg.name}")
    print("plant: HMF 2020K4 emulator in-process, 62.5 kg payload on 2 m, sensors with noise")
    print(f"simulated {result.duration_s:.1f} s in {wall:.1f} s, overruns {result.overruns}")
    print(f"{'actuator':<10}{'unit':<6}{'max |e|':>10}{'rms e':>10}{'peak |u|':>10}")
    for a in AXES:
        unit = cfg.crane.actuators[a].unit
        print(
            f"{a:<10}{unit:<6}{s[a]['max_abs_error']:>10.4f}{s[a]['rms_error']:>10.4f}"
            f"{s[a]['peak_abs_u']:>10.3f}"
        )
    swing = np.array([t.alpha for t in plant.truths])
    print(f"payload swing alpha: rms {np.sqrt(np.mean(swing**2)):.4f} rad")
    ok_err = (
        s["slew"]["max_abs_error"] < 0.04
        and s["main"]["max_abs_error"] < 0.010
        and s["knuckle"]["max_abs_error"] < 0.010
    )
    peaks = [s[a]["peak_abs_u"] for a in AXES]
    ok_peak = all(0.7 <= p <= 0.9 for p in peaks)
    verdict = "PASS" if ok_err and ok_peak and result.fault is None else "FAIL"
    print(
        f"A1 (TARGETS.md): errors < 10 mm / 0.04 rad {'yes' if ok_err else 'NO'}, "
        f"valve peaks near 0.8 {'yes' if ok_peak else 'NO'} -> {verdict}"
    )
    return 0 if verdict == "PASS" else 1
