"""`crane sim PATH_FILE --out DIR`: the whole loop in one process, lockstep, fast as the CPU.

The same service as `crane run` (chain, supervisor, HAL, telemetry) with the simulated clock
and the in-process emulator. Writes DIR/telemetry.csv (every tick) and DIR/summary.json, and
prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from config import CONFIG_DIR, ConfigError, Section
from contracts.hal import HalError
from runtime.core.chain import load_controller
from runtime.core.paths import load_path
from runtime.service.run_config import RunConfig
from runtime.service.runtime_service import RuntimeService, positive_seconds

START = {"slew": 0.0, "main": 1.30, "knuckle": 1.90, "telescope": 2.0}


def controller_file(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return CONFIG_DIR / "controllers" / f"{name}.yaml"


MAX_SIM_S = 3600.0  # a path still running after this is reported, never passed


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crane sim", description=__doc__.splitlines()[0])
    ap.add_argument("path", help="path YAML file")
    ap.add_argument("--out", required=True, help="folder for telemetry.csv and summary.json")
    ap.add_argument("--controller", default="path_p_ff", help="controller name or YAML file")
    ap.add_argument("--payload-mass", type=_finite, default=62.5, help="kg (default 62.5)")
    ap.add_argument("--wire-length", type=_finite, default=2.0, help="m (default 2.0)")
    ap.add_argument(
        "--settle", type=positive_seconds, default=2.0, help="s simulated after the path ends"
    )
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:
        cfg = load_controller(controller_file(args.controller))
        hal = Section(
            {
                "backend": "sim",
                "sim": {
                    "payload_mass": args.payload_mass,
                    "wire_length": args.wire_length,
                    "pose": START,
                },
            },
            "crane sim",
            "hal",
        )
        rc = RunConfig("crane sim", cfg, "sim", "simulated", hal, [], {})
        if not args.out.strip():
            raise ValueError("--out needs a folder name")
        svc = RuntimeService(rc, Path(args.out), lockstep_telemetry=True, overwrite=True)
        spec = load_path(args.path, cfg.crane, svc.axes)
        svc.telemetry.start()
    except (ConfigError, HalError, ValueError) as exc:
        print(f"crane sim: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"crane sim: cannot record into {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    reply = svc.start_path(spec)
    show = not args.no_progress and sys.stderr.isatty()
    t0 = time.perf_counter()

    def progress(k: int) -> None:
        if show and k % 100 == 0:
            p = svc.loop.path.progress
            bar = int(40 * p)
            print(f"\r[{'#' * bar}{'.' * (40 - bar)}] {100 * p:5.1f} %", end="", file=sys.stderr)

    try:
        why = svc.run(reply, settle_s=args.settle, max_s=MAX_SIM_S, on_tick=progress)
    finally:
        svc.close()
    if show:
        print(file=sys.stderr)
    if not reply.ok:
        print(f"crane sim: {reply.message}", file=sys.stderr)
        return 1
    summary = svc.summary()
    summary["path"] = spec.name
    summary["controller"] = cfg.name
    summary["wall_s"] = time.perf_counter() - t0
    unfinished = why == "max_s"
    try:
        Path(args.out, "summary.json").write_text(json.dumps(summary, indent=2))
    except OSError as exc:
        print(f"crane sim: cannot write summary.json: {exc.strerror or exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"path {spec.name!r} with {cfg.name}: {summary['duration_s']:.1f} s simulated "
            f"in {summary['wall_s']:.1f} s"
        )
        print(f"{'actuator':<10}{'max |e|':>10}{'rms e':>10}{'peak |u|':>10}")
        for a, s in summary["actuators"].items():
            print(
                f"{a:<10}{s['max_abs_error']:>10.4f}{s['rms_error']:>10.4f}{s['peak_abs_u']:>10.3f}"
            )
        if "payload" in summary:
            p = summary["payload"]
            print(
                f"payload swing rms: alpha {p['rms_alpha']:.4f} rad, beta {p['rms_beta']:.4f} rad"
            )
        print(
            f"energy drawn {summary['energy_j'] / 1e3:.1f} kJ, overruns {summary['overruns']}, "
            f"telemetry {summary['telemetry']['written']} rows -> {args.out}"
        )
    if summary["fault"] is not None:
        print(f"crane sim: fault: {summary['fault']}", file=sys.stderr)
        return 1
    if unfinished:
        print(f"crane sim: the path had not finished after {MAX_SIM_S:g} s", file=sys.stderr)
        return 1
    return 0
