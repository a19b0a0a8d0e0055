"""Real-time factor of the plant emulator (simulated seconds per wall-clock second).

Full model at h = 0.2 ms (50 sub-steps per 10 ms tick): the compiled kernel alone, the whole
in-process `step()` (kernel + ground truth + sensor model), the same code uncompiled
(NUMBA_DISABLE_JIT=1, in a subprocess), and the first-call compile time with and without
numba's on-disk cache. Each figure is the best of several repeats, because shared machines are
noisy. Run: .venv/bin/python benchmarks/bench_emulator.py
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import sys, time
t0 = time.perf_counter()
from plant_emulator.model import CraneEmulator
from plant_emulator.params import load_emulator
from plant_emulator import kernel as K
emu = CraneEmulator(load_emulator(sys.argv[4]))
emu.reset(pose={"main": 1.35, "knuckle": 1.75, "telescope": 2.5}, payload_mass=200.0)
for a in emu.drives.names:  # EHA plant: drives enabled, poppets open, so the EHAs work
    emu.drive_command(a, enable=True, load_holding=True)
emu.step([0.0] * 5)
ready = time.perf_counter() - t0
mode, ticks, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cmd = [0.4, 0.5, -0.4, 0.3, 0.0]
best = 1e9
for _ in range(repeats):
    t = time.perf_counter()
    if mode == "kernel":
        args = emu.work.args()
        for _ in range(ticks):
            K.advance(emu.y, emu.P, emu.U, emu.n_sub, emu.h, *args)
    else:
        for _ in range(ticks):
            emu.step(cmd)
    best = min(best, time.perf_counter() - t)
print(ready, ticks * emu.params.tick_s / best)
"""


def run(
    mode: str, ticks: int, repeats: int, env: dict | None = None, plant: str = "nominal"
) -> tuple[float, float]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode, str(ticks), str(repeats), plant],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        check=True,
    ).stdout.split()
    return float(out[0]), float(out[1])


def main() -> None:
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    cache = Path(__file__).resolve().parents[1] / "plant_emulator" / "__pycache__"
    for p in cache.glob("kernel.*.nb*"):
        p.unlink()
    cold, _ = run("kernel", 10, 1)
    warm, kernel_rtf = run("kernel", 1000, 5)
    _, plain_rtf = run("step", 5, 1, {"NUMBA_DISABLE_JIT": "1"})
    print(f"start-up incl. compile, empty cache : {cold:6.1f} s")
    print(f"start-up with numba's disk cache     : {warm:6.1f} s")
    print(f"real-time factor, compiled kernel    : {kernel_rtf:6.0f}x   (nominal plant)")
    _, eha_kernel_rtf = run("kernel", 1000, 5, plant="eha")
    print(f"real-time factor, compiled kernel    : {eha_kernel_rtf:6.0f}x   (eha plant)")
    for plant in ("nominal", "lab", "eha"):
        _, step_rtf = run("step", 1000, 5, plant=plant)
        print(
            f"real-time factor, step(), {plant:8s}  : {step_rtf:6.0f}x   (goal >= 200x; kernel +"
            " truth + sensors)"
        )
    print(f"real-time factor, uncompiled step()  : {plain_rtf:6.2f}x")
    print(f"compiled / uncompiled                : {step_rtf / plain_rtf:6.0f}x")


if __name__ == "__main__":
    main()
