"""Operator commands: `crane path start|stop`, `crane estop`, `crane reset`, `crane status`,
`crane paths`. Each is one Zenoh query to crane/<id>/runtime/<command> and prints the reply.

Exit codes: 0 done, 1 refused or no runtime answering, 2 bad usage. ``--json`` prints the
reply as JSON (for scripts). The endpoint comes from ``--connect`` or CRANE_ZENOH_CONNECT
(default tcp/127.0.0.1:7450); credentials from ``--user`` and ``--password-file``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from config.bus import DEFAULT_RUNTIME_ENDPOINT, key, zenoh_config

QUERY_TIMEOUT_S = 5.0


class Client:
    def __init__(self, crane_id: str, connect: list[str], extra: dict | None = None) -> None:
        import zenoh

        self.crane_id = crane_id
        self.connect = connect
        self.session = zenoh.open(zenoh_config(connect=connect, extra=extra))

    def request(self, name: str, args: dict | None = None) -> tuple[bool, dict]:
        """(ok, reply); ok False with an 'error' when refused or nobody answers."""
        base = key(self.crane_id, "runtime")
        deadline = time.monotonic() + 2.0
        while True:  # the link may take a moment to come up after open
            replies = list(
                self.session.get(
                    f"{base}/{name}", payload=json.dumps(args or {}), timeout=QUERY_TIMEOUT_S
                )
            )
            if replies or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        if not replies:
            return False, {
                "error": f"no runtime is listening on {base} (endpoint {', '.join(self.connect)})",
                "no_runtime": True,
            }
        r = replies[0]
        if r.ok is not None:
            return True, json.loads(r.ok.payload.to_bytes())
        try:
            return False, json.loads(r.err.payload.to_bytes())
        except ValueError:
            return False, {"error": r.err.payload.to_string()}

    def close(self) -> None:
        self.session.close()


def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--id", default="hmf1", help="crane id (keys crane/<id>/runtime/...)")
    ap.add_argument("--connect", action="append", default=[], help="Zenoh endpoint of the runtime")
    ap.add_argument("--json", action="store_true", help="print the reply as JSON")
    ap.add_argument("--user", help="Zenoh user name (deployments with authentication)")
    ap.add_argument("--password-file", help="file holding the Zenoh password")


def _client(args) -> Client:
    connect = args.connect or [os.environ.get("CRANE_ZENOH_CONNECT", DEFAULT_RUNTIME_ENDPOINT)]
    extra = {}
    if args.user:
        if not args.password_file:
            raise SystemExit("crane: --user needs --password-file")
        extra = {
            "transport/auth/usrpwd/user": args.user,
            "transport/auth/usrpwd/password": Path(args.password_file).read_text().strip(),
        }
    return Client(args.id, connect, extra)


def _print_status(s: dict) -> None:
    pos = ", ".join(f"{k} {v:.4f}" for k, v in s.get("positions", {}).items())
    t = s.get("timing", {})
    print(f"state {s['state']}" + (f"  path {s['path']}" if s.get("path") else ""))
    if s.get("path"):
        print(f"progress {100 * s['progress']:.1f} %  remaining {s['remaining_s']:.1f} s")
    print(f"positions {pos}")
    if s.get("fault"):
        print(f"fault: {s['fault']}")
    print(
        f"loop: {t.get('ticks', 0)} ticks, {t.get('overruns', 0)} overruns, max lateness "
        f"{t.get('max_lateness_us', 0) / 1e3:.1f} ms, exec p99 {t.get('exec_p99_us', 0):.0f} us; "
        f"telemetry {s['telemetry']['written']} rows, {s['telemetry']['dropped']} dropped"
    )


def main(command: str, argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog=f"crane {command}")
    if command == "path":
        sub = ap.add_subparsers(dest="action", required=True)
        start = sub.add_parser("start", help="start a path: a name the runtime knows, or a file")
        start.add_argument("path", help="path name (crane paths) or a path YAML file")
        _common(start)
        stop = sub.add_parser("stop", help="controlled stop along the ramps")
        _common(stop)
    elif command == "status":
        ap.add_argument("--watch", action="store_true", help="refresh every 0.5 s until Ctrl-C")
        _common(ap)
    else:
        _common(ap)
    args = ap.parse_args(argv)
    client = _client(args)
    try:
        if command == "path" and args.action == "start":
            p = Path(args.path)
            if p.suffix in (".yaml", ".yml") or p.exists():
                try:
                    body = {"yaml": p.read_text(), "source": str(p)}
                except OSError as exc:
                    print(f"crane path start: cannot read {p}: {exc.strerror}", file=sys.stderr)
                    return 1
            else:
                body = {"name": args.path}
            name, req = "path_start", body
        elif command == "path":
            name, req = "path_stop", {}
        else:
            name, req = command, {}
        while True:
            ok, reply = client.request(name, req)
            if args.json:
                print(json.dumps(reply))
            elif not ok:
                print(f"crane {command}: {reply.get('error')}", file=sys.stderr)
            elif command == "status":
                _print_status(reply)
            elif command == "paths":
                print("\n".join(reply["paths"]))
            else:
                print(reply.get("message", "ok"))
            if not (command == "status" and args.watch and ok):
                return 0 if ok else 1
            time.sleep(0.5)
            print()
    except KeyboardInterrupt:
        return 0
    finally:
        client.close()
