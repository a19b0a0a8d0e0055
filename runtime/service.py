"""`crane run`: the runtime service - scheduler, chain, HAL - from one run config.

A run config (config/run/*.yaml) names the controller chain, the crane id, the clock
(realtime or simulated) and the HAL backend. With ``--path`` the service starts that path at
once; with ``--exit-when-done`` it stops when the path has finished and settled, and
``--summary`` writes the tracking figures as JSON. SIGINT/SIGTERM put the valves in neutral and
close the HAL before exiting.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path

from config import CONFIG_DIR, ConfigError
from io_drivers.base import HalError
from io_drivers.factory import make_hal
from io_drivers.sim import SimHal
from runtime.clock import MonotonicClock, SimulatedClock
from runtime.hal_io import HalIO
from runtime.loop import ControlLoop
from runtime.paths import load_path
from runtime.rt import apply_rt, format_report, restore_gc
from runtime.run_config import RunConfig, load_run_config
from runtime.telemetry import BASE_COLUMNS, STATE_CODES, Telemetry


class TrackingStats:
    """Streaming per-actuator tracking figures (no per-tick history kept in memory)."""

    def __init__(self, axes, idx_ref, idx_x, idx_u) -> None:
        self.axes = axes
        self._idx = list(zip(idx_ref, idx_x, idx_u, strict=True))
        n = len(axes)
        self.max_e = [0.0] * n
        self.sum_e2 = [0.0] * n
        self.peak_u = [0.0] * n
        self.n = 0

    def add(self, s) -> None:
        self.n += 1
        for i, (r, x, u) in enumerate(self._idx):
            e = s[r] - s[x]
            ae = -e if e < 0 else e
            if ae > self.max_e[i]:
                self.max_e[i] = ae
            self.sum_e2[i] += e * e
            au = -s[u] if s[u] < 0 else s[u]
            if au > self.peak_u[i]:
                self.peak_u[i] = au

    def summary(self) -> dict:
        n = max(self.n, 1)
        return {
            a: {
                "max_abs_error": self.max_e[i],
                "rms_error": math.sqrt(self.sum_e2[i] / n),
                "peak_abs_u": self.peak_u[i],
            }
            for i, a in enumerate(self.axes)
        }


class RuntimeService:
    """Scheduler + chain + HAL + supervisor, with telemetry and (optionally) Zenoh commands."""

    def __init__(
        self,
        rc: RunConfig,
        out_dir: Path | None = None,
        zenoh_session=None,
        lockstep_telemetry: bool = False,
        paths_dir: Path | None = None,
    ) -> None:
        self.rc = rc
        self.cfg = cfg = rc.controller
        self.hal = make_hal(rc.hal, rc.crane_id, cfg.ts)
        clock = SimulatedClock() if rc.clock == "simulated" else MonotonicClock()
        self.io = HalIO(self.hal, cfg.inputs, cfg.outputs)
        self.loop = ControlLoop(cfg, self.io, clock)
        self.axes = tuple(a.name for a in self.loop.path.axes) if self.loop.path else ()
        self.paths_dir = paths_dir or CONFIG_DIR / "paths"
        chain = self.loop.chain
        self._signals = sorted(chain.signal_index, key=chain.signal_index.get)
        self._extra = [c for c in ("imu_alpha", "imu_beta") if c in self.hal.channels]
        self._truth = isinstance(self.hal, SimHal)
        truth_cols = (
            ["alpha_true", "beta_true", "tip_x", "tip_y", "tip_z", "energy_j"]
            if self._truth
            else []
        )
        columns = list(BASE_COLUMNS) + self._signals + self._extra + truth_cols
        self.stats = TrackingStats(
            self.axes,
            [chain.signal_index[f"path.x_ref_{a}"] for a in self.axes],
            [chain.signal_index[f"x_{a}"] for a in self.axes],
            [chain.signal_index[f"u_{a}"] for a in self.axes],
        )
        self._swing = [0.0, 0.0, 0]
        self.server = None
        if zenoh_session is not None:
            from runtime.command_server import CommandServer

            self.server = CommandServer(zenoh_session, rc.crane_id, self)
        self.telemetry = Telemetry(
            columns,
            out_dir / "telemetry.csv" if out_dir else None,
            publish=self._publish if self.server else None,
            block_when_full=lockstep_telemetry,
        )
        self._n_sig = len(self._signals)
        self._base = len(BASE_COLUMNS)

    # ---- the tick ----
    def tick(self, k: int) -> None:
        loop = self.loop
        loop.tick(k)
        s = loop.chain.signals
        self.stats.add(s)
        row = self.telemetry.row()
        if row is not None:
            timing = loop.scheduler.timing
            row[0] = k
            row[1] = k * self.cfg.ts
            row[2] = STATE_CODES[loop.state.value]
            row[3] = loop.path.progress if loop.path else 0.0
            row[4] = timing.last_lateness_ns / 1e3
            b = self._base
            row[b : b + self._n_sig] = s
            j = b + self._n_sig
            r = self.io.reading
            for ch in self._extra:
                row[j] = r.values[ch] if r is not None else math.nan
                j += 1
            if self._truth:
                tr = self.hal.truth
                row[j : j + 6] = (tr.alpha, tr.beta, *tr.tip, tr.energy_drawn)
                self._swing[0] += tr.alpha * tr.alpha
                self._swing[1] += tr.beta * tr.beta
                self._swing[2] += 1
            self.telemetry.commit()

    def _publish(self, row) -> None:
        msg = {
            "tick": int(row[0]),
            "t": float(row[1]),
            "state": self.loop.state.value,
            "progress": float(row[3]),
        }
        b = self._base
        for i, name in enumerate(self._signals):
            if name.startswith(("x_", "u_", "path.x_ref_")):
                msg[name.removeprefix("path.")] = float(row[b + i])
        self.server.publish(msg)

    def start_path(self, spec):
        """Submit a path, its left-out values filled from where the crane is now."""
        self.io.read_inputs()
        return self.loop.submit(
            "path_start",
            points=spec.resolve(self.measured_positions()),
            speeds=spec.speeds,
            name=spec.name,
        )

    # ---- status for operators ----
    def measured_positions(self) -> list[float]:
        vals = self.io.values
        return [vals[self.cfg.inputs.index(f"x_{a}")] for a in self.axes]

    def path_names(self) -> list[str]:
        return sorted(p.stem for p in self.paths_dir.glob("*.yaml"))

    def status(self) -> dict:
        loop = self.loop
        path = loop.path
        timing = loop.scheduler.timing.summary()
        return {
            "state": loop.state.value,
            "path": loop.path_name if path is not None and path.state.value != "idle" else "",
            "progress": path.progress if path else 0.0,
            "remaining_s": path.remaining_s if path else 0.0,
            "fault": loop.fault,
            "positions": dict(zip(self.axes, self.measured_positions(), strict=True)),
            "hal_faults": list(self.hal.faults),
            "timing": {
                k: timing[k] for k in ("ticks", "overruns", "missed_periods", "max_lateness_us")
            }
            | {"exec_p99_us": timing["exec"]["p99_us"]},
            "telemetry": {"written": self.telemetry.written, "dropped": self.telemetry.dropped},
        }

    def summary(self) -> dict:
        timing = self.loop.scheduler.timing
        out = {
            "duration_s": timing.ticks * self.cfg.ts,
            "overruns": timing.overruns,
            "fault": self.loop.fault,
            "state": self.loop.state.value,
            "actuators": self.stats.summary(),
            "timing": timing.summary(),
            "telemetry": {"written": self.telemetry.written, "dropped": self.telemetry.dropped},
        }
        if self._truth and self._swing[2]:
            n = self._swing[2]
            out["payload"] = {
                "rms_alpha": math.sqrt(self._swing[0] / n),
                "rms_beta": math.sqrt(self._swing[1] / n),
            }
            out["energy_j"] = self.hal.truth.energy_drawn
        if hasattr(self.hal, "counters"):
            out["hal"] = self.hal.counters()
        return out

    def close(self) -> None:
        self.loop.chain.save_states()  # a trained crane starts trained
        self.telemetry.close()
        if self.server is not None:
            self.server.close()
        self.hal.safe_state()
        self.hal.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crane run", description="Run the controller runtime service")
    ap.add_argument("--config", required=True, help="run config (config/run/*.yaml)")
    ap.add_argument("--path", help="path file to start at once")
    ap.add_argument("--exit-when-done", action="store_true", help="stop when the path has finished")
    ap.add_argument("--settle", type=float, default=2.0, help="s to keep running after the path")
    ap.add_argument("--max-seconds", type=float, default=None, help="stop after this long")
    ap.add_argument("--summary", help="write the run summary (JSON) here")
    ap.add_argument("--out", help="folder for telemetry.csv and summary.json")
    ap.add_argument(
        "--listen", action="append", default=[], help="Zenoh endpoint for operator commands"
    )
    ap.add_argument(
        "--no-commands", action="store_true", help="do not serve operator commands on Zenoh"
    )
    ap.add_argument(
        "--emulator", action="append", default=[], help="zenoh backend: emulator endpoint"
    )
    args = ap.parse_args(argv)
    try:
        rc = load_run_config(args.config)
    except ConfigError as exc:
        print(f"crane run: {exc}", file=sys.stderr)
        return 1
    if args.emulator:
        if rc.hal.string("backend") != "zenoh":
            print("crane run: --emulator needs the zenoh HAL backend", file=sys.stderr)
            return 2
        rc.hal.data["zenoh"] = {**rc.hal.data.get("zenoh", {}), "connect": args.emulator}
    session = None
    if not args.no_commands:
        import zenoh

        from config.bus import zenoh_config

        listen = args.listen or rc.zenoh_listen
        session = zenoh.open(zenoh_config(listen=listen, extra=rc.zenoh_extra))
    out = Path(args.out) if args.out else None
    try:
        svc = RuntimeService(rc, out, session)
    except (ConfigError, HalError) as exc:
        print(f"crane run: {exc}", file=sys.stderr)
        if session is not None:
            session.close()
        return 1
    cfg = rc.controller
    reply = None
    if args.path:
        try:
            spec = load_path(args.path, cfg.crane, svc.axes)
        except ConfigError as exc:
            print(f"crane run: {exc}", file=sys.stderr)
            svc.close()
            return 1
        reply = svc.start_path(spec)
    settle = [math.ceil(args.settle / cfg.ts)]
    stop = [False]

    def on_signal(signum, _frame):
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def tick(k: int) -> bool:
        svc.tick(k)
        if reply is not None and k == 0 and not reply.ok:
            print(f"crane run: path refused: {reply.message}", file=sys.stderr)
            return False
        if args.exit_when_done and svc.loop.state.value in ("IDLE", "FAULT", "ESTOP") and k > 0:
            settle[0] -= 1
            if settle[0] <= 0 or svc.loop.fault is not None:
                return False
        return not stop[0]

    svc.telemetry.start()
    steps = apply_rt(cfg.rt) if rc.clock == "realtime" else []
    if steps:
        print("RT set-up: " + format_report(steps), flush=True)
    print(
        f"crane run: {cfg.name} on {rc.hal.string('backend')}, "
        f"commands on crane/{rc.crane_id}/runtime/*",
        flush=True,
    )
    max_ticks = math.ceil(args.max_seconds / cfg.ts) if args.max_seconds else None
    try:
        svc.loop.scheduler.run(tick, max_ticks)
    finally:
        restore_gc()
        svc.close()
        summary = svc.summary()
        if session is not None:
            session.close()
    text = json.dumps(summary, indent=2)
    if args.summary:
        Path(args.summary).write_text(text)
    if out:
        (out / "summary.json").write_text(text)
    print(
        json.dumps(
            {k: summary[k] for k in ("duration_s", "overruns", "fault", "actuators")}, indent=2
        )
    )
    if reply is not None and not reply.ok:
        return 1
    return 0 if summary["fault"] is None else 1
