"""The main job end to end: `crane demo` runs the path and prints its summary."""

import subprocess
import sys

from config import CONFIG_DIR
from plant_emulator.ideal_actuators import ideal_hal
from runtime.apps.sim import simulate_path
from runtime.core.chain import load_controller
from runtime.core.paths import load_path


def test_crane_demo_runs_on_the_emulator_and_meets_a1():
    """`crane demo` exits 0 only when row A1 of TARGETS.md holds on the physical emulator."""
    proc = subprocess.run(
        [sys.executable, "-m", "runtime.cli", "demo"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for word in ("slew", "main", "knuckle", "max |e|", "overruns", "-> PASS"):
        assert word in proc.stdout


def test_path_tracking_on_ideal_actuators_is_tight_and_peaks_near_u_threshold(path_cfg_file):
    """With exact feedforward gains the error is set by the deadband and spool lag only."""
    cfg = load_controller(path_cfg_file)
    axes = ("slew", "main", "knuckle")
    start = load_path(CONFIG_DIR / "paths" / "demo.yaml", cfg.crane, axes).start
    hal = ideal_hal(cfg.crane, axes, cfg.ts, start)
    res = simulate_path(cfg, hal, [[1.0, 1.30, 1.90], [0.0, 1.60, 1.50]])
    s = res.tracking
    assert s["slew"]["max_abs_error"] < 0.04 and s["main"]["max_abs_error"] < 0.01
    # slew alone in segment 1 runs at u_threshold vmax: the command before the deadband is
    # 0.8 vmax kff = 0.8 * 0.1 * 8.84 = 0.707, plus a small feedback part
    slew = cfg.crane.actuators["slew"]
    expected = 0.8 * slew.vmax_out * slew.kff_out
    assert abs(res["pff_slew.u"].max() - expected) < 0.02
