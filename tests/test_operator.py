"""The operator CLI against a live runtime and emulator (separate processes, Zenoh on loopback)."""

import json
import signal
import subprocess
import sys
import time

import pytest
from conftest import free_port

from config.bus import zenoh_config

zenoh = pytest.importorskip("zenoh")


def crane(*args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "runtime.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    emu_ep, rt_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path_factory.mktemp("run")
    emu = subprocess.Popen(
        [sys.executable, "-m", "runtime.cli", "emulator", "--listen", emu_ep, "--id", "hmf1"],
        stdout=subprocess.DEVNULL,
    )
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "runtime.cli",
            "run",
            "--config",
            "config/run/sil_zenoh.yaml",
            "--emulator",
            emu_ep,
            "--listen",
            rt_ep,
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    cli = ("--connect", rt_ep)
    deadline = time.monotonic() + 120
    while crane("status", *cli).returncode != 0:
        if time.monotonic() > deadline or run.poll() is not None:
            emu.kill()
            run.kill()
            pytest.fail(
                f"runtime did not come up: {run.stderr.read() if run.poll() is not None else ''}"
            )
        time.sleep(0.5)
    yield {"cli": cli, "emu_ep": emu_ep, "rt_ep": rt_ep, "run": run, "emu": emu, "out": out}
    for p in (run, emu):
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def status(live):
    return json.loads(crane("status", *live["cli"], "--json").stdout)


def test_paths_and_status(live):
    r = crane("paths", *live["cli"])
    assert r.returncode == 0 and "demo" in r.stdout.split()
    s = status(live)
    assert s["state"] == "IDLE" and set(s["positions"]) == {"slew", "main", "knuckle"}
    r = crane("status", *live["cli"])
    assert r.returncode == 0 and "state IDLE" in r.stdout


def test_bad_inputs_are_refused_with_the_reason(live, tmp_path):
    cli = live["cli"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("points:\n  - {main: 1.4\n  - {slew: 0}\n")
    r = crane("path", "start", str(bad), *cli)
    assert r.returncode == 1 and "line 3" in r.stderr
    far = tmp_path / "far.yaml"
    far.write_text("points:\n  - {main: 1.4}\n  - {knuckle: 2.6}\n")
    r = crane("path", "start", str(far), *cli)
    assert (
        r.returncode == 1
        and "points[1].knuckle: 2.6 m is above the knuckle limit 2.02 m" in r.stderr
    )
    r = crane("path", "start", "nowhere", *cli)
    assert r.returncode == 1 and "unknown path 'nowhere'" in r.stderr
    r = crane("path", "stop", *cli)
    assert r.returncode == 1 and "not valid in IDLE" in r.stderr
    r = crane("launch")
    assert r.returncode == 2
    assert status(live)["state"] == "IDLE"


def test_start_while_running_estop_within_a_tick_and_reset(live):
    cli = live["cli"]
    session = zenoh.open(zenoh_config(connect=[live["rt_ep"]]))
    try:
        states = session.declare_subscriber(
            "crane/hmf1/runtime/state", zenoh.handlers.FifoChannel(100000)
        )
        r = crane("path", "start", "demo", *cli)
        assert r.returncode == 0, r.stderr
        time.sleep(3.0)
        r = crane("path", "start", "demo", *cli)
        assert r.returncode == 1 and "not valid in RUNNING" in r.stderr
        r = crane("reset", *cli)
        assert r.returncode == 1 and "not valid in RUNNING" in r.stderr
        r = crane("estop", *cli, "--json")
        assert r.returncode == 0 and json.loads(r.stdout)["state"] == "ESTOP"
        time.sleep(0.5)
        msgs = []
        while (m := states.try_recv()) is not None:
            msgs.append(json.loads(m.payload.to_bytes()))
        moving = [m for m in msgs if m["state"] == "RUNNING"]
        stopped = [m for m in msgs if m["state"] == "ESTOP"]
        assert moving and any(abs(m["u_main"]) > 0.2 or abs(m["u_slew"]) > 0.2 for m in moving)
        first = min(stopped, key=lambda m: m["tick"])
        assert first["tick"] == max(m["tick"] for m in moving) + 1  # the next tick
        assert all(m[f"u_{a}"] == 0.0 for m in stopped for a in ("slew", "main", "knuckle"))
        r = crane("path", "start", "demo", *cli)
        assert r.returncode == 1 and "not valid in ESTOP" in r.stderr
        assert crane("reset", *cli).returncode == 0
        assert status(live)["state"] == "IDLE"
    finally:
        session.close()


def test_no_runtime_listening_is_said_and_exits_1():
    r = crane("status", "--connect", f"tcp/127.0.0.1:{free_port()}", timeout=60)
    assert r.returncode == 1 and "no runtime is listening" in r.stderr


def test_killing_the_runtime_mid_path_makes_the_valves_go_neutral(live):
    cli = live["cli"]
    assert crane("path", "start", "demo", *cli).returncode == 0
    session = zenoh.open(zenoh_config(connect=[live["emu_ep"]]))
    try:
        sensors = session.declare_subscriber(
            "crane/hmf1/emulator/sensors", zenoh.handlers.RingChannel(1)
        )

        def spools():
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                s = sensors.try_recv()
                if s is not None:
                    v = json.loads(s.payload.to_bytes())["values"]
                    return [v[f"spool_{a}"] for a in ("slew", "main", "knuckle")]
                time.sleep(0.01)
            raise AssertionError("no sensor samples")

        time.sleep(3.0)
        assert max(abs(s) for s in spools()) > 0.2  # moving
        live["run"].send_signal(signal.SIGKILL)  # no clean shutdown: commands just stop
        live["run"].wait(timeout=10)
        time.sleep(0.6)  # 0.1 s command timeout + spool lag
        assert max(abs(s) for s in spools()) < 0.01
    finally:
        session.close()
