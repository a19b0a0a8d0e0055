"""`crane hmi [--connect EP] [--listen 127.0.0.1:PORT]`: the operator HMI in the browser.

A Starlette app served by uvicorn, talking to the runtime over Zenoh with the operator CLI's
session and request code (``runtime.apps.client``: the same endpoint, credentials, client
mode, error messages). What it shows comes from what the runtime already publishes: the live
state (``crane/<id>/runtime/state``, every tick, sent by the runtime's telemetry writer thread,
never its loop) and the ``status`` query, polled twice a second; the page gets both through one
server-sent-event stream at 20 Hz. Several cranes (through ``crane router``) are listed and
each is commanded by its own id.

Commands: every POST is decoded against its schema in ``contracts.operator`` here (a request
the CLI could not send is refused with the same message the runtime would give) and sent
as the CLI sends it, so the runtime validates it once more and its access control decides
(a viewer's commands never reach it). The e-stop has its own threads, so no slow request
can hold it up; it needs nothing but a Zenoh link: one per crane the HMI has ever listed, one
for e-stop-all and one for ids it has never listed (found by attack: e-stops to crane ids
nobody serves, 1 s each, held a shared pool and delayed the real one by N/4 s). Other
commands and the path lists run at most 4 at a time, and only for cranes the HMI has listed
(an <img> on any page can send a GET).

The server listens only where told (default 127.0.0.1:8460). A command must be JSON from the
page's own origin and the Host must be the one listened on: another site open in the
operator's browser cannot command the crane through it (cross-site requests, DNS rebinding).
The e-stop alone is taken from anyone who reaches the server, in any form: stopping is never
the hazard, a stop refused for its form would be.
The page's assets are files of this package (uPlot, MIT licence beside it): no internet.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import ipaddress
import sys
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import msgspec
from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from contracts.operator import MAX_PAYLOAD_BYTES, RequestError, decode_request
from runtime.apps.client import CRANE_ID, Client, UsageError, request_all

STATIC = Path(__file__).parent / "static"
DEFAULT_LISTEN = "127.0.0.1:8460"
COMMANDS = ("path_start", "path_stop", "estop", "reset")
HISTORY = 3000  # live-state samples kept per crane: 30 s at 100 Hz
PUSH_S = 0.05  # the page gets an update 20 times a second
POLL_S = 0.5  # status of each crane
CRANES_S = 2.0  # which cranes are alive
RELINK_S = 3.0  # a session with no link, or no crane, this long is opened again
MAX_COMMANDS = 4  # non-e-stop commands in flight at once; more are answered "busy"
MAX_ESTOPS_QUEUED = 8  # e-stops waiting on one worker; more are answered "in flight"
_FIELDS = ("tick", "t", "state", "progress")  # besides x_*, x_ref_*, u_*, imu_*


class Backend:
    """The Zenoh side: one operator session, the live state of every crane, their status."""

    def __init__(self, connect: list[str], extra: dict, crane_id: str | None = None) -> None:
        self.connect, self.extra = connect, extra
        self.preferred = crane_id
        self._lock = threading.Lock()
        self._samples: dict[str, deque] = {}
        self._seq = 0
        self.bad_messages = 0
        self.cranes: list[str] = []
        # every crane id ever listed, never pruned: a crane that drops out of the list for a
        # moment (a starved runtime's liveliness reply late) keeps its own e-stop worker
        self.seen: set[str] = set()
        self._status: dict[str, tuple[float, bool, dict]] = {}
        self._inflight: set[str] = set()
        # e-stop workers: one per crane seen alive, "*" for e-stop-all, "?" for other ids
        self._estops: dict[str, tuple[ThreadPoolExecutor, threading.BoundedSemaphore]] = {}
        self._commands = ThreadPoolExecutor(MAX_COMMANDS, thread_name_prefix="hmi-command")
        self._polls = ThreadPoolExecutor(8, thread_name_prefix="hmi-status")
        self._busy = threading.BoundedSemaphore(MAX_COMMANDS)
        self._decode = msgspec.json.Decoder(dict[str, float | int | str | None])
        self._stop = threading.Event()
        self._unlinked_since: float | None = None
        self.client: Client = self._open()
        self._thread = threading.Thread(target=self._poll, name="hmi-poll", daemon=True)
        self._thread.start()

    # ---- the session ----
    def _open(self) -> Client:
        client = Client(self.preferred or "hmf1", self.connect, self.extra)
        self._sub = client.session.declare_subscriber("crane/*/runtime/state", self._on_state)
        return client

    def _on_state(self, sample) -> None:  # a Zenoh thread: decode, keep, never raise
        try:
            parts = str(sample.key_expr).split("/")
            msg = self._decode.decode(sample.payload.to_bytes())
            if len(parts) != 4 or not CRANE_ID.fullmatch(parts[1]) or len(msg) > 64:
                raise ValueError("not a crane's state")
            keep = {
                k: v for k, v in msg.items() if k in _FIELDS or k.startswith(("x_", "u_", "imu_"))
            }
            with self._lock:
                self._seq += 1
                keep["seq"] = self._seq
                keep["rx"] = time.monotonic()
                self._samples.setdefault(parts[1], deque(maxlen=HISTORY)).append(keep)
        except Exception:
            self.bad_messages += 1

    @property
    def linked(self) -> bool:
        try:
            return self.client.linked()
        except Exception:  # a session being replaced
            return False

    def _poll(self) -> None:
        next_cranes = 0.0
        while not self._stop.wait(POLL_S):
            try:
                now = time.monotonic()
                if now >= next_cranes:
                    self._refresh_cranes(now)
                    next_cranes = now + CRANES_S
                for cid in self.cranes:
                    if cid not in self._inflight:  # one status query per crane at a time
                        self._inflight.add(cid)
                        self._polls.submit(self._poll_status, cid)
            except Exception as exc:  # the poller must outlive anything
                print(f"crane hmi: poll: {type(exc).__name__}: {exc}", file=sys.stderr)

    def _refresh_cranes(self, now: float) -> None:
        ids, _ = self.client.cranes(timeout_s=0.3)
        with self._lock:
            seen = set(self._samples)
        ids = sorted(set(ids or []) | {c for c in seen if self._fresh(c, now)})
        self.cranes = ids
        self.seen.update(ids)
        if self.linked and ids:
            self._unlinked_since = None
        elif self._unlinked_since is None:
            self._unlinked_since = now
        elif now - self._unlinked_since > RELINK_S:  # a router that came up after us, say
            self._unlinked_since = None
            old, self.client = self.client, self._open()
            with contextlib.suppress(Exception):
                old.close()

    def _fresh(self, cid: str, now: float) -> bool:
        with self._lock:
            q = self._samples.get(cid)
            return bool(q) and now - q[-1]["rx"] < 2.0

    def _poll_status(self, cid: str) -> None:
        try:
            ok, reply = self.client.request("status", None, cid)
            self._status[cid] = (time.monotonic(), ok, reply)
        except Exception as exc:
            self._status[cid] = (time.monotonic(), False, {"error": f"{exc}"[:300]})
        finally:
            self._inflight.discard(cid)

    # ---- what the page reads ----
    def since(self, cid: str, seq: int, limit: int = HISTORY) -> list[dict]:
        with self._lock:
            q = self._samples.get(cid)
            if not q:
                return []
            out = []
            for s in reversed(q):
                if s["seq"] <= seq or len(out) >= limit:
                    break
                out.append(s)
        out.reverse()
        return out

    def snapshot(self, cid: str | None) -> dict:
        now = time.monotonic()
        cranes = {}
        for c in self.cranes:
            st = self._status.get(c)
            cranes[c] = st[2].get("state", "?") if st and st[1] else "?"
        out: dict = {"link": self.linked, "cranes": cranes}
        st = self._status.get(cid) if cid else None
        if st is not None:
            out["status_age_s"] = round(now - st[0], 3)
            out["status" if st[1] else "status_error"] = st[2] if st[1] else st[2].get("error")
        return out

    # ---- commands ----
    def estop_worker(self, cid: str | None) -> tuple[ThreadPoolExecutor, threading.Semaphore]:
        """The worker an e-stop to ``cid`` runs on (None: to all) and its queue's slots."""
        name = "*" if cid is None else cid if cid in self.seen else "?"
        with self._lock:
            if name not in self._estops:
                self._estops[name] = (
                    ThreadPoolExecutor(1, thread_name_prefix=f"hmi-estop-{name}"),
                    threading.BoundedSemaphore(MAX_ESTOPS_QUEUED),
                )
            return self._estops[name]

    def known(self, cid: str) -> str | None:
        """Why ``cid`` is not a crane to command here (None: one the HMI has listed)."""
        if cid in self.seen:
            return None
        seen = ", ".join(sorted(self.seen)) or "none"
        return f"no runtime of crane {cid} has been seen here (cranes seen: {seen})"

    def estop(self, cid: str | None) -> tuple[bool, dict]:
        if cid is None:
            results, why = request_all(self.client, "estop")
            if why:
                return False, {"error": why}
            return all(ok for ok, _ in results.values()), {
                "message": "; ".join(
                    f"{c}: {r.get('message') or r.get('error')}" for c, (_, r) in results.items()
                ),
                "cranes": {c: r.get("state", "?") for c, (_, r) in results.items()},
            }
        return self.client.request("estop", None, cid)

    def command(self, cid: str, name: str, args: dict) -> tuple[bool, dict]:
        return self.client.request(name, args, cid)

    def paths(self, cid: str) -> tuple[bool, dict]:
        return self.client.request("paths", None, cid)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            pools = [pool for pool, _ in self._estops.values()]
        for pool in (*pools, self._commands, self._polls):
            pool.shutdown(wait=False, cancel_futures=True)
        with contextlib.suppress(Exception):
            self.client.close()


def _encode(obj) -> bytes:
    return msgspec.json.encode(obj)  # NaN and inf as null: the browser's JSON.parse takes it


def _json(body: dict, status: int = 200) -> Response:
    return Response(_encode(body), status_code=status, media_type="application/json")


def make_app(backend: Backend, host: str) -> Starlette:
    """The HMI's routes on ``backend``; ``host``: the address listened on (for the Host check)."""

    def crane_of(request: Request) -> str:
        cid = request.path_params["crane"]
        if not CRANE_ID.fullmatch(cid):
            raise ValueError(f"not a crane id: {cid[:64]!r}")
        return cid

    def refuse_foreign(request: Request) -> Response | None:
        """A POST only as JSON from this page's own origin (no cross-site command)."""
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return _json({"ok": False, "error": "commands must be sent as application/json"}, 415)
        origin = request.headers.get("origin")
        if origin is not None and origin != f"{request.url.scheme}://{request.headers['host']}":
            return _json({"ok": False, "error": f"cross-origin command refused ({origin})"}, 403)
        return None

    async def run(pool: ThreadPoolExecutor, fn, *args) -> tuple[bool, dict]:
        return await asyncio.wrap_future(pool.submit(fn, *args))

    async def estop(cid: str | None) -> Response:
        pool, slots = backend.estop_worker(cid)
        if not slots.acquire(blocking=False):  # those queued will stop it: say so at once
            who = "every crane" if cid is None else f"crane {cid}"
            return _json({"ok": False, "error": f"e-stops to {who} already in flight"}, 503)
        try:
            ok, reply = await run(pool, backend.estop, cid)
        finally:
            slots.release()
        return _json({"ok": ok, **reply}, 200 if ok else 502)

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def cranes(request: Request) -> Response:
        return _json(backend.snapshot(None) | {"preferred": backend.preferred})

    async def paths(request: Request) -> Response:
        try:
            cid = crane_of(request)
        except ValueError as exc:
            return _json({"ok": False, "error": str(exc)}, 400)
        why = backend.known(cid)
        if why is not None:
            return _json({"ok": False, "error": why}, 404)
        if not backend._busy.acquire(blocking=False):
            return _json({"ok": False, "error": "busy: commands are in flight"}, 429)
        try:
            ok, reply = await run(backend._commands, backend.paths, cid)
        finally:
            backend._busy.release()
        return _json({"ok": ok, **reply}, 200 if ok else 502)

    async def command(request: Request) -> Response:
        name = request.path_params["command"]
        try:
            cid = crane_of(request)
        except ValueError as exc:
            return _json({"ok": False, "error": str(exc)}, 400)
        if name == "estop":  # whatever the body, type or origin: a stop depends on nothing
            return await estop(cid)
        refused = refuse_foreign(request)
        if refused is not None:
            return refused
        if name not in COMMANDS:
            return _json({"ok": False, "error": f"unknown command {name[:64]!r}"}, 404)
        why = backend.known(cid)
        if why is not None:
            return _json({"ok": False, "error": why}, 404)
        body = await _read_body(request)
        if body is None:
            return _json({"ok": False, "error": f"body over {MAX_PAYLOAD_BYTES} bytes"}, 413)
        try:
            req = decode_request(name, body)
        except RequestError as exc:  # what the runtime would answer, without asking it
            return _json({"ok": False, "error": str(exc)}, 400)
        args = {k: v for k, v in msgspec.structs.asdict(req).items() if v is not None}
        if not backend._busy.acquire(blocking=False):
            return _json({"ok": False, "error": "busy: commands are in flight"}, 429)
        try:
            ok, reply = await run(backend._commands, backend.command, cid, name, args)
        finally:
            backend._busy.release()
        return _json({"ok": ok, **reply}, 200 if ok else 409)

    async def estop_all(request: Request) -> Response:
        return await estop(None)

    async def stream(request: Request) -> Response:
        cid = request.query_params.get("crane") or None
        if cid is not None and not CRANE_ID.fullmatch(cid):
            return _json({"ok": False, "error": "not a crane id"}, 400)

        async def events():
            seq = 0
            yield b"retry: 1000\n\n"
            while True:
                snap = backend.snapshot(cid)
                samples = backend.since(cid, seq) if cid else []
                if samples:
                    seq = samples[-1]["seq"]
                snap["samples"] = [
                    {k: v for k, v in s.items() if k not in ("seq", "rx")} for s in samples
                ]
                yield b"data: " + _encode(snap) + b"\n\n"
                if await request.is_disconnected():
                    return
                await asyncio.sleep(PUSH_S)

        return StreamingResponse(
            events(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
        )

    hosts = ["*"] if _any_address(host) else sorted({host, "localhost", "127.0.0.1", "[::1]"})
    return Starlette(
        routes=[
            Route("/", index),
            Route("/api/cranes", cranes),
            Route("/api/stream", stream),
            Route("/api/estop_all", estop_all, methods=["POST"]),
            Route("/api/{crane}/paths", paths),
            Route("/api/{crane}/{command}", command, methods=["POST"]),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ],
        middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts)],
    )


async def _read_body(request: Request) -> bytes | None:
    """The body, or None past the schema's cap (read no further than that)."""
    chunks, n = [], 0
    async for chunk in request.stream():
        n += len(chunk)
        if n > MAX_PAYLOAD_BYTES:
            return None
        chunks.append(chunk)
    return b"".join(chunks)


def _any_address(host: str) -> bool:
    with contextlib.suppress(ValueError):
        return ipaddress.ip_address(host.strip("[]")).is_unspecified
    return False


def parse_listen(text: str) -> tuple[str, int]:
    """HOST:PORT (IPv6 in brackets); argparse type."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT like {DEFAULT_LISTEN}, got {text!r}")
    return host.strip("[]"), int(port)


def main(argv: list[str] | None = None) -> int:
    from runtime.apps import client as cli

    ap = argparse.ArgumentParser(
        prog="crane hmi", description="the operator HMI in the browser, on the runtime over Zenoh"
    )
    ap.add_argument(
        "--listen",
        type=parse_listen,
        default=parse_listen(DEFAULT_LISTEN),
        help=f"HOST:PORT the web page is served on (default {DEFAULT_LISTEN}: this host only)",
    )
    ap.add_argument("--id", help="the crane shown first (default: the first one alive)")
    ap.add_argument("--connect", action="append", default=[], help="Zenoh endpoint (or router)")
    ap.add_argument("--user", help="Zenoh user name (deployments with authentication)")
    ap.add_argument("--password-file", help="file holding the Zenoh password")
    args = ap.parse_args(argv)
    host, port = args.listen
    try:
        connect = cli._connect(args)
        extra = cli._credentials(args)
        if args.id is not None and not CRANE_ID.fullmatch(args.id):
            raise UsageError(f"--id: not a crane id: {args.id!r}")
    except UsageError as exc:
        print(f"crane hmi: {exc}", file=sys.stderr)
        return 2
    import uvicorn
    import zenoh

    try:
        backend = Backend(connect, extra, args.id)
    except zenoh.ZError as exc:
        print(f"crane hmi: cannot open a Zenoh session: {exc}", file=sys.stderr)
        return 1
    config = uvicorn.Config(
        make_app(backend, host),
        host=host,
        port=port,
        log_level="warning",
        lifespan="off",
        timeout_graceful_shutdown=2,  # the event streams end with the server
    )
    server = uvicorn.Server(config)
    shown = f"[{host}]" if ":" in host else host
    print(f"crane hmi: http://{shown}:{port}/ (runtime at {', '.join(connect)})", flush=True)
    try:
        server.run()
    except KeyboardInterrupt:  # uvicorn raises the SIGINT it caught again once it has stopped
        pass
    finally:
        backend.close()
    return 0 if server.started else 1
