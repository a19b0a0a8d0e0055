"""Operator commands: `crane path start|stop`, `crane estop`, `crane reset`, `crane status`,
`crane paths`. Each is one Zenoh query to crane/<id>/runtime/<command> and prints the reply.

Exit codes: 0 done, 1 refused, no runtime answering or the session not accepted, 2 bad usage
(a malformed endpoint, an unreadable password file). ``--json`` prints the
reply as JSON (for scripts). The endpoint comes from ``--connect`` or CRANE_ZENOH_CONNECT
(default tcp/127.0.0.1:7450); credentials from ``--user`` and ``--password-file``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

from config.bus import DEFAULT_RUNTIME_ENDPOINT, endpoint_problem, key, zenoh_config

QUERY_TIMEOUT_S = 5.0
JOIN_TIMEOUT_S = 3.0  # the link may take a moment to come up after open


class UsageError(Exception):
    """Bad command-line input: one line for the user, exit code 2."""


def _probe(endpoint: str, timeout_s: float = 1.0) -> bool | None:
    """Does anything accept a TCP connection at a tcp/tls/ws endpoint? None: cannot tell."""
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls", "ws"):
        return None
    host, _, port = addr.split("?")[0].split("#")[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


def join_error(connect: list[str]) -> str:
    """Why no session could be joined at ``connect``, as honestly as the endpoints tell.

    Zenoh does not report a refused authentication to the opener: the link just never comes
    up. A plain TCP connect tells "nothing listens there" apart from "something listens but
    did not take this session", which, at a runtime's endpoint, is a refused credential.
    """
    eps = ", ".join(connect)
    probes = [_probe(ep) for ep in connect]
    if any(probes):
        return (
            f"could not join: authentication refused or no runtime at {eps} (something accepts "
            "connections there but did not accept this Zenoh session: check --user and "
            "--password-file)"
        )
    if probes and all(p is False for p in probes):
        return f"no runtime is listening at {eps} (could not join: nothing accepts connections)"
    return f"could not join: authentication refused or no runtime at {eps}"


class Client:
    def __init__(self, crane_id: str, connect: list[str], extra: dict | None = None) -> None:
        import zenoh

        self.crane_id = crane_id
        self.connect = connect
        self.session = zenoh.open(zenoh_config(connect=connect, extra=extra))
        self._checked = False

    def _joined(self) -> bool:
        deadline = time.monotonic() + JOIN_TIMEOUT_S
        while not list(self.session.info.peers_zid()):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def _runtime_alive(self, base: str) -> bool:
        deadline = time.monotonic() + 1.0
        while True:  # the token's declaration may arrive just after the link
            if list(self.session.liveliness().get(f"{base}/alive", timeout=0.5)):
                return True
            if time.monotonic() > deadline:
                return False

    def request(self, name: str, args: dict | None = None) -> tuple[bool, dict]:
        """(ok, reply); ok False with an 'error' when refused or nobody answers."""
        base = key(self.crane_id, "runtime")
        if not self._checked:
            if not self._joined():
                return False, {"error": join_error(self.connect), "no_runtime": True}
            if not self._runtime_alive(base):
                return False, {
                    "error": f"joined {', '.join(self.connect)} but no runtime is listening on "
                    f"{base} (another crane id, or this identity may not see the runtime)",
                    "no_runtime": True,
                }
            self._checked = True
        replies = list(
            self.session.get(
                f"{base}/{name}", payload=json.dumps(args or {}), timeout=QUERY_TIMEOUT_S
            )
        )
        if not replies:
            return False, {
                "error": f"the runtime on {base} did not answer {name!r}: refused by its access "
                f"control (this identity's role may not {name}) or no answer within "
                f"{QUERY_TIMEOUT_S:g} s",
                "no_answer": True,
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


def _connect(args: argparse.Namespace) -> list[str]:
    if args.connect:
        connect, where = args.connect, "--connect"
    else:
        connect = [os.environ.get("CRANE_ZENOH_CONNECT", DEFAULT_RUNTIME_ENDPOINT)]
        where = "CRANE_ZENOH_CONNECT" if "CRANE_ZENOH_CONNECT" in os.environ else "--connect"
    for ep in connect:
        problem = endpoint_problem(ep)
        if problem:
            raise UsageError(f"{where}: {problem}")
    return connect


def _credentials(args: argparse.Namespace) -> dict:
    if not args.user and not args.password_file:
        return {}
    if not args.user:
        raise UsageError("--password-file needs --user")
    if not args.password_file:
        raise UsageError("--user needs --password-file")
    try:
        password = Path(args.password_file).read_text().strip()
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise UsageError(f"cannot read --password-file {args.password_file}: {reason}") from None
    if not password:
        raise UsageError(f"--password-file {args.password_file} is empty")
    return {"transport/auth/usrpwd/user": args.user, "transport/auth/usrpwd/password": password}


def _client(args: argparse.Namespace) -> Client:
    """The session to the runtime; UsageError for bad arguments."""
    return Client(args.id, _connect(args), _credentials(args))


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
    import zenoh

    try:
        client = _client(args)
    except UsageError as exc:
        print(f"crane {command}: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:  # the session itself could not be opened
        print(f"crane {command}: cannot open a Zenoh session: {exc}", file=sys.stderr)
        return 1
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
