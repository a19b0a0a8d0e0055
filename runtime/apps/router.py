"""`crane router`: one Zenoh router in front of several cranes' runtimes (a yard, a test hall).

A session in Zenoh's router mode, from the eclipse-zenoh package (no zenohd binary): it
connects to each runtime's operator endpoint (``--connect``, one per crane; each runtime
listens on its own, as it does alone) and listens for operator tools on ``--listen``
(default tcp/127.0.0.1:7460, loopback only unless told otherwise). Operator tools connect to
the router in client mode (``crane status --all``, ``crane estop --id X``, ``crane hmi``);
every crane keeps its own keys, crane/<id>/runtime/..., so a command names one crane, and
``--all`` asks each alive runtime by its exact key. A runtime that is down or restarts is
linked again when it listens (Zenoh retries the connect).

The router opens its links to the runtimes without credentials: a runtime with
authentication on refuses it (its operators connect to it directly), so the router never
becomes a way around a runtime's roles.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from config.bus import endpoint_problem, zenoh_config

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7460"


def router_config_extra() -> dict:
    """Router mode; links to runtimes not up yet are retried, not a failed start."""
    return {"mode": "router", "connect/exit_on_failure": False}


def cranes(session, timeout_s: float = 1.0) -> list[str]:
    """The crane ids whose runtime's alive token this session sees."""
    ids = set()
    for r in session.liveliness().get("crane/*/runtime/alive", timeout=timeout_s):
        if r.ok is not None:
            parts = str(r.ok.key_expr).split("/")
            if len(parts) == 4:
                ids.add(parts[1])
    return sorted(ids)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="crane router",
        description="a Zenoh router in front of several cranes' runtimes",
    )
    ap.add_argument(
        "--listen",
        action="append",
        default=[],
        help=f"endpoint for operator tools (default {DEFAULT_ROUTER_ENDPOINT}; repeatable)",
    )
    ap.add_argument(
        "--connect",
        action="append",
        default=[],
        help="a runtime's operator endpoint (its zenoh.listen; repeat for each crane)",
    )
    ap.add_argument("--quiet", action="store_true", help="do not print the cranes it sees")
    args = ap.parse_args(argv)
    listen = args.listen or [DEFAULT_ROUTER_ENDPOINT]
    for flag, eps in (("--listen", listen), ("--connect", args.connect)):
        for ep in eps:
            problem = endpoint_problem(ep)
            if problem:
                print(f"crane router: {flag}: {problem}", file=sys.stderr)
                return 2
    if not args.connect:
        print("crane router: name each runtime's endpoint with --connect", file=sys.stderr)
        return 2
    import zenoh

    extra = router_config_extra()
    try:
        session = zenoh.open(zenoh_config(listen=listen, connect=args.connect, extra=extra))
    except zenoh.ZError as exc:  # a port in use, an address not on this host
        print(f"crane router: cannot open the router on {listen}: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(
        f"crane router: listening on {', '.join(listen)}, runtimes at {', '.join(args.connect)}",
        flush=True,
    )
    seen: list[str] | None = None
    try:
        while not stop.wait(1.0):
            if args.quiet:
                continue
            now = cranes(session, timeout_s=0.5)
            if now != seen:
                print(f"crane router: cranes {', '.join(now) or 'none'} ({time.strftime('%X')})")
                sys.stdout.flush()
                seen = now
    finally:
        session.close()
    return 0
