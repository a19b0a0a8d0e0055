"""The emulator as a Zenoh node: sensor samples and ground truth out, valve commands in.

Keys, all under crane/<id>/emulator/ (payloads JSON; the README has the full table):
sensors and truth are published every tick; valves is subscribed ({seq, commands}); step
(lockstep only), reset, fault, info and shutdown are queries with a reply or an error reply;
alive is a liveliness token.

In real-time mode the node ticks on its own 10 ms clock with the newest valve command; a
command older than ``command_timeout_s`` (default 0.1 s) is replaced by neutral, so the crane
stops if its controller dies. In lockstep mode it advances only on a step request, for
deterministic cross-process tests. Zenoh callbacks only hand data over (a latest-value slot,
a FIFO of queries); all work happens on the node's own thread.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
from collections import deque
from typing import Any

from config.bus import key, zenoh_config
from plant_emulator.model import CraneEmulator
from plant_emulator.sensors import SensorSample

FAULT_KINDS = (
    "sensor_freeze",
    "sensor_dropout",
    "sensor_clear",
    "valve_stuck",
    "valve_free",
    "valve_slow",
    "supply_loss",
    "supply_restore",
    "payload_impulse",
    "wind_gust",
)


def sample_to_json(seq: int, s: SensorSample) -> dict:
    return {
        "seq": seq,
        "tick": s.tick,
        "t": s.t,
        "values": {k: (None if v != v else v) for k, v in s.values.items()},
        "valid": s.valid,
    }


def truth_to_json(seq: int, tick: int, tr) -> dict:
    return {
        "seq": seq,
        "tick": tick,
        "t": tr.t,
        "actuators": tr.actuators,
        "tip": list(tr.tip),
        "tip_rigid": list(tr.tip_rigid),
        "payload": list(tr.payload),
        "alpha": tr.alpha,
        "beta": tr.beta,
        "flex_angle": tr.flex_angle,
        "supply_pressure": tr.supply_pressure,
        "hydraulic_power": tr.hydraulic_power,
        "energy_drawn": tr.energy_drawn,
    }


class RequestError(ValueError):
    """A request the node refuses; the message goes back in the error reply."""


class EmulatorNode:
    def __init__(
        self,
        emulator: CraneEmulator,
        crane_id: str = "hmf1",
        mode: str = "realtime",
        listen: tuple[str, ...] = (),
        connect: tuple[str, ...] = (),
        command_timeout_s: float = 0.1,
        zenoh_extra: dict | None = None,
    ) -> None:
        if mode not in ("realtime", "lockstep"):
            raise ValueError(f"mode must be 'realtime' or 'lockstep', got {mode!r}")
        if not command_timeout_s > 0:
            raise ValueError(f"command_timeout_s must be > 0, got {command_timeout_s}")
        self.emu = emulator
        self.crane_id = crane_id
        self.mode = mode
        self.command_timeout_s = command_timeout_s
        self._listen, self._connect, self._extra = listen, connect, zenoh_extra
        self._latest_command: deque = deque(maxlen=1)  # (monotonic_ns, seq, commands)
        self._command = [0.0] * 5
        self._command_time_ns = 0
        self.command_timeouts = 0
        self.bad_commands = 0
        self.seq = 0
        self._stop = threading.Event()

    # ---- Zenoh callbacks: parse and hand over, never block ----
    def _on_valves(self, sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
            cmds = [float(c) for c in msg["commands"]]
            if len(cmds) not in (4, 5) or not all(math.isfinite(c) for c in cmds):
                raise ValueError
        except (ValueError, KeyError, TypeError):
            self.bad_commands += 1
            return
        self._latest_command.append((time.monotonic_ns(), msg.get("seq"), cmds))

    # ---- requests ----
    def _handle(self, name: str, args: dict) -> dict:
        emu = self.emu
        if name == "info":
            return {
                "mode": self.mode,
                "tick": emu.tick,
                "crane_id": self.crane_id,
                "command_timeout_s": self.command_timeout_s,
                "command_timeouts": self.command_timeouts,
                "bad_commands": self.bad_commands,
                "step_s": emu.h,
                "tick_s": emu.params.tick_s,
            }
        if name == "step":
            if self.mode != "lockstep":
                raise RequestError("step is only accepted in lockstep mode")
            if "commands" in args:
                cmds = args["commands"]
                if not isinstance(cmds, list) or len(cmds) not in (4, 5):
                    raise RequestError("'commands' must be a list of 4 or 5 numbers")
                self._command = [float(c) for c in cmds] + [0.0] * (5 - len(cmds))
            return self._tick()
        if name == "reset":
            try:
                emu.reset(
                    pose=args.get("pose"),
                    payload_mass=args.get("payload_mass"),
                    wire_length=args.get("wire_length"),
                    alpha=float(args.get("alpha", 0.0)),
                    beta=float(args.get("beta", 0.0)),
                    seed=args.get("seed"),
                )
            except (ValueError, TypeError) as exc:
                raise RequestError(f"reset refused: {exc}") from None
            self._command = [0.0] * 5
            self._latest_command.clear()
            return {"tick": emu.tick}
        if name == "fault":
            return self._fault(args)
        if name == "shutdown":
            self._stop.set()
            return {"stopping": True}
        raise RequestError(f"unknown request {name!r} (info, step, reset, fault, shutdown)")

    def _fault(self, a: dict) -> dict:
        kind = a.get("kind")
        emu = self.emu
        try:
            if kind in ("sensor_freeze", "sensor_dropout"):
                (emu.sensors.freeze if kind == "sensor_freeze" else emu.sensors.dropout)(
                    a["channel"]
                )
            elif kind == "sensor_clear":
                emu.sensors.clear(a.get("channel"))
            elif kind in ("valve_stuck", "valve_free"):
                emu.valve_stuck(a["actuator"], kind == "valve_stuck")
            elif kind == "valve_slow":
                emu.valve_slow(a["actuator"], float(a.get("factor", 5.0)))
            elif kind in ("supply_loss", "supply_restore"):
                emu.supply_loss(kind == "supply_loss")
            elif kind == "payload_impulse":
                emu.payload_impulse([float(v) for v in a["impulse"]])
            elif kind == "wind_gust":
                emu.wind_gust([float(v) for v in a["force"]], float(a["duration_s"]))
            else:
                raise RequestError(f"unknown fault kind {kind!r} (kinds: {', '.join(FAULT_KINDS)})")
        except KeyError as exc:
            raise RequestError(f"fault {kind!r} needs the argument {exc.args[0]!r}") from None
        except ValueError as exc:
            raise RequestError(f"fault {kind!r} refused: {exc}") from None
        return {"applied": kind}

    # ---- the tick ----
    def _tick(self) -> dict:
        sample, truth = self.emu.step(self._command)
        self.seq += 1
        s = sample_to_json(self.seq, sample)
        t = truth_to_json(self.seq, sample.tick, truth)
        self._pub_sensors.put(json.dumps(s))
        self._pub_truth.put(json.dumps(t))
        return {"sensors": s, "truth": t}

    def _take_command(self) -> None:
        now = time.monotonic_ns()
        try:
            t_ns, _seq, cmds = self._latest_command.popleft()
            self._command = cmds + [0.0] * (5 - len(cmds))
            self._command_time_ns = t_ns
        except IndexError:
            pass
        if self._command_time_ns and now - self._command_time_ns > self.command_timeout_s * 1e9:
            if any(self._command):
                self.command_timeouts += 1
            self._command = [0.0] * 5  # the valves' own command timeout: neutral

    def _serve(self, queries) -> None:
        for query in queries:
            name = str(query.key_expr).rsplit("/", 1)[-1]
            try:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                args: Any = json.loads(raw) if raw else {}
                if not isinstance(args, dict):
                    raise RequestError("the request payload must be a JSON object")
                reply = self._handle(name, args)
            except json.JSONDecodeError as exc:
                query.reply_err(json.dumps({"error": f"malformed JSON: {exc}"}))
            except RequestError as exc:
                query.reply_err(json.dumps({"error": str(exc)}))
            else:
                query.reply(query.key_expr, json.dumps(reply))
            finally:
                query.drop()  # sends the final reply marker now, not when garbage-collected

    def run(self) -> None:
        """Open the session, serve until a shutdown request (or ``stop()``), close."""
        import zenoh

        base = key(self.crane_id, "emulator")
        with zenoh.open(zenoh_config(self._listen, self._connect, self._extra)) as session:
            block = zenoh.CongestionControl.BLOCK
            self._pub_sensors = session.declare_publisher(
                f"{base}/sensors", congestion_control=block, express=True
            )
            self._pub_truth = session.declare_publisher(f"{base}/truth", congestion_control=block)
            session.declare_subscriber(f"{base}/valves", self._on_valves)
            queryable = session.declare_queryable(f"{base}/*")
            token = session.liveliness().declare_token(f"{base}/alive")
            try:
                if self.mode == "lockstep":
                    while not self._stop.is_set():
                        q = queryable.recv()
                        self._serve([q])
                else:
                    self._run_realtime(queryable)
            finally:
                token.undeclare()

    def _run_realtime(self, queryable) -> None:
        period = round(self.emu.params.tick_s * 1e9)
        t0 = time.monotonic_ns()
        k = 0
        while not self._stop.is_set():
            pending = []
            while (q := queryable.try_recv()) is not None:
                pending.append(q)
            self._serve(pending)
            self._take_command()
            self._tick()
            k += 1
            deadline = t0 + k * period
            behind = (time.monotonic_ns() - deadline) // period
            if behind > 0:  # a stall: catch up (the real crane does not pause), up to 10 ticks
                if behind > 10:
                    k += behind - 10
                continue
            time.sleep(max(deadline - time.monotonic_ns(), 0) / 1e9)

    def stop(self) -> None:
        self._stop.set()


def main(argv: list[str] | None = None) -> int:
    import argparse

    from config.bus import DEFAULT_ENDPOINT
    from plant_emulator.params import DEFAULT_EMULATOR, load_emulator

    ap = argparse.ArgumentParser(
        prog="crane emulator", description="HMF 2020K4 plant emulator node (Zenoh)"
    )
    ap.add_argument("--config", default=str(DEFAULT_EMULATOR), help="emulator YAML")
    ap.add_argument("--id", default="hmf1", help="crane id: keys are crane/<id>/emulator/...")
    ap.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    ap.add_argument(
        "--listen",
        action="append",
        default=[],
        help=f"endpoint to listen on (default {DEFAULT_ENDPOINT})",
    )
    ap.add_argument("--connect", action="append", default=[], help="endpoint to connect to")
    ap.add_argument(
        "--command-timeout", type=float, default=0.1, help="s without a command -> neutral"
    )
    ap.add_argument("--transport", choices=("zenoh", "can"), default="zenoh")
    ap.add_argument(
        "--can-interface", default="socketcan", help="python-can interface (--transport can)"
    )
    ap.add_argument("--can-channel", default="vcan0", help="python-can channel (--transport can)")
    ap.add_argument(
        "--can-option", action="append", default=[], help="KEY=VALUE python-can bus option"
    )
    ap.add_argument("--summary", help="--transport can: write the valve counters here on exit")
    ap.add_argument("--payload-mass", type=float, default=None)
    ap.add_argument("--wire-length", type=float, default=None)
    args = ap.parse_args(argv)
    listen = args.listen or ([] if args.connect else [DEFAULT_ENDPOINT])
    emu = CraneEmulator(load_emulator(args.config))
    emu.reset(payload_mass=args.payload_mass, wire_length=args.wire_length)
    if args.transport == "can":
        from plant_emulator.can_node import run_can_node

        options = {}
        for item in args.can_option:
            name, _, value = item.partition("=")
            options[name] = int(value) if value.isdigit() else value
        return run_can_node(
            emu, args.can_interface, args.can_channel, options, args.command_timeout, args.summary
        )
    node = EmulatorNode(
        emu, args.id, args.mode, tuple(listen), tuple(args.connect), args.command_timeout
    )
    print(
        f"emulator node crane/{args.id}/emulator/* ({args.mode}) on {listen or args.connect}",
        flush=True,
    )

    def on_signal(signum, frame) -> None:
        # realtime: finish the tick and close the session cleanly; lockstep blocks in recv(),
        # so interrupt it. Installed explicitly, so SIGTERM (systemd, the demo) stops the node
        # too, and an inherited "ignore SIGINT" (a background job) does not make it unstoppable.
        node.stop()
        if node.mode == "lockstep":
            raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with contextlib.suppress(KeyboardInterrupt):
        node.run()
    return 0
