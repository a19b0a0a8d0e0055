"""`crane demo`: the best end-to-end run that exists, and what it shows.

Today: the 3-actuator point-to-point path of config/paths/demo.yaml through the real control
chain (path generator, P + velocity feedforward, deadband compensation), on the scheduler with
the simulated clock, against ideal valve-driven actuators (plant_emulator/ideal_actuators.py).
The ideal actuators have the valves' deadbands and spool lag but no hydraulics or mechanics, so
the figures show the controller and runtime working, not the seed's crane results.
"""

from __future__ import annotations

from config import CONFIG_DIR
from plant_emulator.ideal_actuators import IdealActuators, ideal_axes_from_crane
from runtime.chain import load_controller
from runtime.paths import load_path
from runtime.sim import run_path, tracking_summary


def main() -> int:
    cfg = load_controller(CONFIG_DIR / "controllers" / "path_p_ff.yaml")
    axes = ("slew", "main", "knuckle")
    spec = load_path(CONFIG_DIR / "paths" / "demo.yaml", cfg.crane, axes)
    start = [0.0, 1.30, 1.90]
    points = spec.resolve(start)
    plant = IdealActuators(ideal_axes_from_crane(cfg.crane, axes), cfg.ts, start)
    result = run_path(cfg, plant, points, spec.speeds)
    summary = tracking_summary(result, axes)
    print("crane demo: path", repr(spec.name), f"({len(points)} points) on", cfg.name)
    print("plant: ideal valve-driven actuators (deadband + spool lag, no hydraulics);")
    print("       the physical HMF 2020K4 emulator replaces it when it lands.")
    print(f"simulated {result.duration_s:.1f} s in lockstep, overruns {result.overruns}")
    print(f"{'actuator':<10}{'unit':<6}{'max |e|':>10}{'rms e':>10}{'peak |u|':>10}")
    for a in axes:
        s = summary[a]
        print(
            f"{a:<10}{cfg.crane.actuators[a].unit:<6}{s['max_abs_error']:>10.4f}"
            f"{s['rms_error']:>10.4f}{s['peak_abs_u']:>10.3f}"
        )
    return 0 if result.fault is None else 1
