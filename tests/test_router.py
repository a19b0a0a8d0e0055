"""Several cranes through one `crane router`: three runtimes under different crane ids on
loopback, one `crane status --all` lists them, an e-stop to one crane stops only that crane
(the others keep running their paths), an e-stop to all stops all with every valve neutral.
The router listens only where told."""

import contextlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import free_port

from config import CONFIG_DIR
from config.bus import zenoh_config

zenoh = pytest.importorskip("zenoh")

ROOT = Path(__file__).resolve().parent.parent
CRANE = (sys.executable, "-m", "runtime.cli")
NOBODY = ("--connect", "tcp/127.0.0.1:1", "--quiet")  # a router with no runtime behind it


def crane(*args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "runtime.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def run_config(folder: Path, crane_id: str, ep: str, extra: str = "", auth: str = "") -> Path:
    cfg = folder / f"run-{crane_id}.yaml"
    cfg.write_text(
        f"controller: {CONFIG_DIR}/controllers/path_p_ff.yaml\n"
        f"crane_id: {crane_id}\nclock: realtime\n"
        f'zenoh:\n  listen: ["{ep}"]\n' + (f"  auth: {auth}\n" if auth else "") + ""
        "hal: {backend: sim}\n"
        # as the SIL configs: a shared VM stalls processes for a while at times
        "scheduler: {overrun_policy: catch_up, max_consecutive_overruns: 100}\n" + extra
    )
    return cfg


class Runtime:
    """`crane run` on the in-process plant, serving operators at its own endpoint."""

    def __init__(
        self, folder: Path, crane_id: str, extra: str = "", args=(), auth: str = ""
    ) -> None:
        self.id = crane_id
        self.ep = f"tcp/127.0.0.1:{free_port()}"
        self.cfg = run_config(folder, crane_id, self.ep, extra, auth)
        self.out = folder / f"out-{crane_id}"
        self.proc = subprocess.Popen(
            [*CRANE, "run", "--config", str(self.cfg), "--out", str(self.out), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )

    def wait_ready(self, deadline: float, *cred) -> None:
        while crane("status", "--id", self.id, "--connect", self.ep, *cred).returncode != 0:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.stop()
                pytest.fail(f"runtime {self.id} did not come up: {self.proc.stderr.read()}")
            time.sleep(0.5)

    def stop(self) -> dict | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        with contextlib.suppress(OSError, ValueError):
            return json.loads((self.out / "summary.json").read_text())
        return None


def start_runtimes(folder: Path, ids, extra: str = "", cred=()) -> list[Runtime]:
    rts = [Runtime(folder, i, extra) for i in ids]
    deadline = time.monotonic() + 180  # generous: three start-ups on two loaded cores
    for rt in rts:
        rt.wait_ready(deadline, *cred)
    return rts


class Router:
    def __init__(self, runtimes) -> None:
        self.ep = f"tcp/127.0.0.1:{free_port()}"
        connect = [a for rt in runtimes for a in ("--connect", rt.ep)]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "runtime.cli", "router", "--listen", self.ep, *connect],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )

    def wait_for(self, ids, timeout_s: float = 60) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            r = crane("status", "--all", "--json", "--connect", self.ep)
            if r.returncode == 0 and sorted(json.loads(r.stdout)) == sorted(ids):
                return json.loads(r.stdout)
            if time.monotonic() > deadline or self.proc.poll() is not None:
                pytest.fail(f"router never showed {ids}: {r.stdout} {r.stderr}")
            time.sleep(0.5)

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


IDS = ("crane-a", "crane-b", "crane-c")


@pytest.fixture(scope="module")
def yard(tmp_path_factory):
    folder = tmp_path_factory.mktemp("yard")
    rts = start_runtimes(folder, IDS)
    router = Router(rts)
    try:
        router.wait_for(IDS)
        yield rts, router
    finally:
        rc = router.stop()
        for rt in rts:
            rt.stop()
        assert rc == 0


def states(router) -> dict:
    r = crane("status", "--all", "--json", "--connect", router.ep)
    assert r.returncode == 0, r.stderr
    return {cid: s["state"] for cid, s in json.loads(r.stdout).items()}


def wait_states(router, want: dict, timeout_s: float = 30) -> dict:
    deadline = time.monotonic() + timeout_s
    while (got := states(router)) != want and time.monotonic() < deadline:
        time.sleep(0.3)
    return got


def test_status_all_lists_every_crane_through_the_router(yard):
    _, router = yard
    r = crane("status", "--all", "--connect", router.ep)
    assert r.returncode == 0, r.stderr
    assert [line.split(":")[0] for line in r.stdout.splitlines()] == list(IDS)
    assert all(line.endswith(": IDLE") for line in r.stdout.splitlines()), r.stdout


def test_an_estop_to_one_crane_stops_only_it_and_an_estop_to_all_stops_all(yard):
    rts, router = yard
    for rt in rts:
        r = crane("path", "start", "demo", "--id", rt.id, "--connect", router.ep)
        assert r.returncode == 0, r.stderr
    assert wait_states(router, dict.fromkeys(IDS, "RUNNING")) == dict.fromkeys(IDS, "RUNNING")
    with zenoh.open(zenoh_config(connect=[router.ep], extra={"mode": "client"})) as s:
        last = {}
        sub = s.declare_subscriber(  # noqa: F841 - held for its callback
            "crane/*/runtime/state",
            lambda m: last.update(
                {str(m.key_expr).split("/")[1]: json.loads(m.payload.to_bytes())}
            ),
        )
        r = crane("estop", "--id", "crane-b", "--connect", router.ep)
        assert r.returncode == 0 and "e-stop" in r.stdout, r.stdout + r.stderr
        time.sleep(1.0)  # the others go on moving meanwhile
        assert states(router) == {"crane-a": "RUNNING", "crane-b": "ESTOP", "crane-c": "RUNNING"}
        r = crane("estop", "--all", "--connect", router.ep)
        assert r.returncode == 0, r.stdout + r.stderr
        assert len(r.stdout.splitlines()) == 3 and "ESTOP" in r.stdout
        assert states(router) == dict.fromkeys(IDS, "ESTOP")
        time.sleep(0.5)
        for cid in IDS:  # what each runtime sends its valves, seen through the router
            msg = last[cid]
            assert msg["state"] == "ESTOP"
            assert [msg[f"u_{a}"] for a in ("slew", "main", "knuckle")] == [0.0, 0.0, 0.0]
    r = crane("reset", "--all", "--connect", router.ep)
    assert r.returncode == 0, r.stdout + r.stderr
    assert wait_states(router, dict.fromkeys(IDS, "IDLE")) == dict.fromkeys(IDS, "IDLE")


def test_estop_all_with_no_runtime_behind_the_router_says_so(tmp_path):
    port = free_port()
    router = subprocess.Popen(
        [*CRANE, "router", "--listen", f"tcp/127.0.0.1:{port}", *NOBODY],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert router.stdout.readline().startswith("crane router: listening on")
        r = crane("estop", "--all", "--connect", f"tcp/127.0.0.1:{port}")
        assert r.returncode == 1
        assert r.stderr == f"crane estop: no runtime is alive at tcp/127.0.0.1:{port}\n"
    finally:
        router.send_signal(signal.SIGINT)
        assert router.wait(timeout=20) == 0


def test_the_router_listens_only_on_its_endpoint_and_refuses_bad_ones():
    from test_zenoh_sessions import LOOPBACK, listeners

    port = free_port()
    router = subprocess.Popen(
        [*CRANE, "router", "--listen", f"tcp/127.0.0.1:{port}", *NOBODY],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        router.stdout.readline()
        time.sleep(0.5)
        assert listeners(router.pid) == {(LOOPBACK, port)}
    finally:
        router.send_signal(signal.SIGINT)
        router.wait(timeout=20)
    r = crane("router", "--listen", "0.0.0.0:7460", "--connect", "tcp/127.0.0.1:1")
    assert r.returncode == 2 and "--listen" in r.stderr and "Traceback" not in r.stderr
    r = crane("estop", "--all", "--id", "x")
    assert r.returncode == 2 and "give --id or --all, not both" in r.stderr


def test_the_hmi_lists_every_crane_and_commands_each_by_its_id(yard):
    pytest.importorskip("starlette")
    from test_hmi import Hmi

    _, router = yard
    hmi = Hmi(router.ep)
    try:
        for cid in IDS:
            hmi.wait_crane(cid, "IDLE")
        assert sorted(hmi.get("/api/cranes")["cranes"]) == list(IDS)
        status, reply = hmi.post("/api/crane-c/path_start", '{"name": "demo"}')
        assert status == 200 and reply["state"] == "RUNNING", reply
        hmi.wait_crane("crane-c", "RUNNING")
        status, reply = hmi.post("/api/crane-a/estop")
        assert status == 200 and reply["state"] == "ESTOP", reply
        time.sleep(0.5)
        assert states(router) == {"crane-a": "ESTOP", "crane-b": "IDLE", "crane-c": "RUNNING"}
        status, reply = hmi.post("/api/estop_all")
        assert status == 200 and reply["cranes"] == dict.fromkeys(IDS, "ESTOP"), reply
        assert states(router) == dict.fromkeys(IDS, "ESTOP")
    finally:
        assert hmi.stop() == 0
    deadline = time.monotonic() + 60
    while states(router) != dict.fromkeys(IDS, "IDLE"):  # reset is refused while settling
        crane("reset", "--all", "--connect", router.ep)
        assert time.monotonic() < deadline
        time.sleep(0.5)
