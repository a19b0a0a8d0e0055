"""`crane run`: the runtime service - scheduler, chain, HAL - from one run config.

A run config (config/run/*.yaml) names the controller chain, the crane id, the clock
(realtime or simulated) and the HAL backend. With ``--path`` the service starts that path at
once; with ``--exit-when-done`` it stops when the path has finished and settled, and
``--summary`` writes the tracking figures as JSON. SIGINT/SIGTERM put the valves in neutral and
close the HAL before exiting.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
from pathlib import Path

from config import ConfigError, Section, load_yaml
from io_drivers.base import HalError
from io_drivers.factory import make_hal
from runtime.chain import ControllerConfig, load_controller
from runtime.clock import MonotonicClock, SimulatedClock
from runtime.hal_io import HalIO
from runtime.loop import ControlLoop
from runtime.paths import load_path
from runtime.rt import RtSettings, apply_rt, format_report, restore_gc
from runtime.scheduler import OverrunPolicy
from runtime.sim import SignalLog, tracking_summary


@dataclasses.dataclass
class RunConfig:
    file: str
    controller: ControllerConfig
    crane_id: str
    clock: str
    hal: Section


def load_run_config(path: str | Path) -> RunConfig:
    path = Path(path)
    root = Section(load_yaml(path), path)
    root.reject_unknown(
        ("controller", "crane_id", "clock", "hal", "rt", "scheduler", "description")
    )
    ctrl_path = (path.parent / root.string("controller")).resolve()
    if not ctrl_path.exists():
        raise root.error("controller", f"controller file {ctrl_path} not found")
    controller = load_controller(ctrl_path)
    if root.has("rt"):
        rt = root.section("rt")
        rt.reject_unknown(("enabled", "priority", "lock_memory", "cpus", "freeze_gc"))
        controller = dataclasses.replace(
            controller,
            rt=RtSettings(
                enabled=rt.boolean("enabled", False),
                priority=rt.integer("priority", 80, lo=1, hi=99),
                lock_memory=rt.boolean("lock_memory", True),
                cpus=tuple(rt.raw("cpus", [])),
                freeze_gc=rt.boolean("freeze_gc", True),
            ),
        )
    if root.has("scheduler"):
        sch = root.section("scheduler")
        sch.reject_unknown(("overrun_policy", "max_consecutive_overruns"))
        base = controller.scheduler
        controller = dataclasses.replace(
            controller,
            scheduler=dataclasses.replace(
                base,
                overrun_policy=OverrunPolicy(
                    sch.string(
                        "overrun_policy", base.overrun_policy.value, choices=("skip", "catch_up")
                    )
                ),
                max_consecutive_overruns=sch.integer(
                    "max_consecutive_overruns", base.max_consecutive_overruns, lo=1, hi=10_000
                ),
            ),
        )
    hal = root.section("hal")
    hal.string("backend", choices=("sim", "zenoh", "can"))
    return RunConfig(
        file=str(path),
        controller=controller,
        crane_id=root.string("crane_id", "hmf1"),
        clock=root.string("clock", "realtime", choices=("realtime", "simulated")),
        hal=hal,
    )


def summarise(log: SignalLog, loop: ControlLoop, hal, axes) -> dict:
    res = log.result(loop.cfg.ts, loop.scheduler.timing.overruns, loop.fault)
    out = {
        "duration_s": res.duration_s,
        "overruns": res.overruns,
        "fault": res.fault,
        "timing": loop.scheduler.timing.summary(),
        "actuators": tracking_summary(res, axes) if res.duration_s > 0 else {},
    }
    if hasattr(hal, "counters"):
        out["hal"] = hal.counters()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crane run", description="Run the controller runtime service")
    ap.add_argument("--config", required=True, help="run config (config/run/*.yaml)")
    ap.add_argument("--path", help="path file to start at once")
    ap.add_argument("--exit-when-done", action="store_true", help="stop when the path has finished")
    ap.add_argument("--settle", type=float, default=2.0, help="s to keep running after the path")
    ap.add_argument("--max-seconds", type=float, default=3600.0)
    ap.add_argument("--summary", help="write the tracking summary (JSON) here")
    args = ap.parse_args(argv)
    try:
        rc = load_run_config(args.config)
        hal = make_hal(rc.hal, rc.crane_id, rc.controller.ts)
    except (ConfigError, HalError) as exc:
        print(f"crane run: {exc}", file=sys.stderr)
        return 1
    cfg = rc.controller
    clock = SimulatedClock() if rc.clock == "simulated" else MonotonicClock()
    io = HalIO(hal, cfg.inputs, cfg.outputs)
    loop = ControlLoop(cfg, io, clock)
    axes = tuple(a.name for a in loop.path.axes) if loop.path else ()
    if args.path:
        try:
            spec = load_path(args.path, cfg.crane, axes)
        except ConfigError as exc:
            print(f"crane run: {exc}", file=sys.stderr)
            hal.close()
            return 1
        first = io.read_inputs()
        start = [first[cfg.inputs.index(f"x_{a}")] for a in axes]
        reply = loop.submit("path_start", points=spec.resolve(start), speeds=spec.speeds)
    log = SignalLog(loop.chain, math.ceil(args.max_seconds / cfg.ts) + 1)
    settle = [math.ceil(args.settle / cfg.ts)]
    stop = [False]

    def on_signal(signum, _frame):
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def tick(k: int) -> bool:
        loop.tick(k)
        log.record(k)
        if args.path and k == 0 and not reply.ok:
            print(f"crane run: path refused: {reply.message}", file=sys.stderr)
            return False
        if (
            args.exit_when_done
            and loop.path is not None
            and loop.path.state.value == "idle"
            and k > 0
        ):
            settle[0] -= 1
            if settle[0] <= 0:
                return False
        return not stop[0]

    steps = apply_rt(cfg.rt) if rc.clock == "realtime" else []
    if steps:
        print("RT set-up: " + format_report(steps), flush=True)
    try:
        loop.scheduler.run(tick, math.ceil(args.max_seconds / cfg.ts))
    finally:
        restore_gc()
        hal.safe_state()
        summary = summarise(log, loop, hal, axes)
        hal.close()
    if args.summary:
        Path(args.summary).write_text(json.dumps(summary, indent=2))
    print(
        json.dumps(
            {k: summary[k] for k in ("duration_s", "overruns", "fault", "actuators")}, indent=2
        )
    )
    if args.path and not reply.ok:
        return 1
    return 0 if summary["fault"] is None else 1
