"""Operator commands and live state over Zenoh, under crane/<id>/runtime/.

Queries (JSON payload, one reply each: ok with a message, or an error saying why; a refused
command changes nothing): path_start {name} or {yaml, source}, path_stop, estop, reset,
set_param {block, param, value}, status, paths. Publication: state, every tick. Liveliness
token: alive. The README has the table. Queries are served on this module's own thread,
which hands the command to the loop's slot and waits for the loop's answer; Zenoh's threads
only enqueue.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

from config import ConfigError
from config.bus import key
from runtime.paths import load_path

COMMAND_TIMEOUT_S = 2.0


class CommandServer:
    def __init__(self, session, crane_id: str, service) -> None:
        import zenoh

        self.service = service
        self.base = key(crane_id, "runtime")
        self._queryable = session.declare_queryable(f"{self.base}/*")
        self._pub = session.declare_publisher(
            f"{self.base}/state", congestion_control=zenoh.CongestionControl.DROP
        )
        self._token = session.liveliness().declare_token(f"{self.base}/alive")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="commands", daemon=True)
        self._thread.start()

    def publish(self, message: dict) -> None:
        self._pub.put(json.dumps(message))

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                query = self._queryable.recv()
            except Exception:  # the session closed under us: the service is stopping
                return
            name = str(query.key_expr).rsplit("/", 1)[-1]
            try:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                args = json.loads(raw) if raw else {}
                if not isinstance(args, dict):
                    raise ValueError("the request payload must be a JSON object")
                ok, reply = self.handle(name, args)
            except (ValueError, json.JSONDecodeError) as exc:
                ok, reply = False, {"error": f"malformed request: {exc}"}
            if ok:
                query.reply(query.key_expr, json.dumps(reply))
            else:
                query.reply_err(json.dumps(reply))
            query.drop()

    def handle(self, name: str, args: dict) -> tuple[bool, dict]:
        svc = self.service
        if name == "status":
            return True, svc.status()
        if name == "paths":
            return True, {"paths": svc.path_names()}
        if name == "path_start":
            try:
                args = {**args, **self._resolve_path(args)}
            except (ConfigError, ValueError) as exc:
                return False, {"error": str(exc)}
        if name not in ("path_start", "path_stop", "estop", "reset", "set_param"):
            return False, {"error": f"unknown request {name!r}"}
        reply = svc.loop.submit(name, **args)
        if not reply.wait(COMMAND_TIMEOUT_S):
            return False, {
                "error": f"the control loop did not take the command within {COMMAND_TIMEOUT_S} s"
            }
        body = {"message": reply.message, **reply.data, "state": svc.loop.state.value}
        return (
            (True, body) if reply.ok else (False, {"error": reply.message, "state": body["state"]})
        )

    def _resolve_path(self, args: dict) -> dict:
        svc = self.service
        axes = svc.axes
        if "yaml" in args:
            spec = load_path(
                args.get("source", "<path>"), svc.cfg.crane, axes, text=str(args["yaml"])
            )
        elif "name" in args:
            p = svc.paths_dir / f"{args['name']}.yaml"
            if not p.exists():
                known = ", ".join(svc.path_names()) or "none"
                raise ValueError(f"unknown path {args['name']!r} (known: {known})")
            spec = load_path(p, svc.cfg.crane, axes)
        else:
            raise ValueError("path_start needs 'name' or 'yaml'")
        start = svc.measured_positions()
        return {"points": spec.resolve(start), "speeds": spec.speeds, "name": spec.name}

    def close(self) -> None:
        self._stop.set()
        self._token.undeclare()


def path_names(folder: Path) -> list[str]:
    return sorted(p.stem for p in folder.glob("*.yaml"))
