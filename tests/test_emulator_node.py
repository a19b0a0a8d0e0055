"""The emulator's Zenoh node, in its own process, on loopback only."""

import json
import signal
import subprocess
import sys
import threading
import time

import pytest
from conftest import free_port
from hypothesis import given, settings
from hypothesis import strategies as st

from config.bus import zenoh_config
from contracts.signals import ACTUATORS
from plant_emulator.model import CraneEmulator
from plant_emulator.node import FAULT_KINDS, EmulatorNode, sample_to_json, truth_to_json

zenoh = pytest.importorskip("zenoh")


def start_node(*args: str, **popen) -> tuple[subprocess.Popen, str]:
    """`crane emulator ARGS` in its own process, listening on a free loopback port."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "runtime.cli", "emulator", *args, "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )
    return proc, endpoint


@pytest.fixture(scope="module")
def node():
    proc, endpoint = start_node("--mode", "lockstep", "--id", "t1")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if list(session.liveliness().get("crane/t1/emulator/alive", timeout=0.5)):
            break
        if proc.poll() is not None:
            pytest.fail(f"emulator node exited: {proc.stderr.read()}")
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("emulator node did not come up within 60 s")
    yield session, proc
    session.close()
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)


def request(session, name, args=None, timeout=10.0):
    replies = list(
        session.get(f"crane/t1/emulator/{name}", payload=json.dumps(args or {}), timeout=timeout)
    )
    assert len(replies) == 1
    r = replies[0]
    if r.ok is not None:
        return True, json.loads(r.ok.payload.to_bytes())
    return False, json.loads(r.err.payload.to_bytes())


def commands(k):
    return [0.5, 0.6, -0.5, 0.0, 0.0] if k < 60 else [0.0] * 5


def test_lockstep_node_gives_the_in_process_trajectory(node):
    session, _ = node
    ok, _ = request(session, "reset", {"payload_mass": 100.0, "seed": 11, "alpha": 0.02})
    assert ok
    remote = [request(session, "step", {"commands": commands(k)})[1] for k in range(120)]
    emu = CraneEmulator()
    emu.reset(payload_mass=100.0, seed=11, alpha=0.02)
    for k in range(120):
        sample, truth = emu.step(commands(k))
        local_s = sample_to_json(remote[k]["sensors"]["seq"], sample)
        local_t = truth_to_json(remote[k]["truth"]["seq"], sample.tick, truth)
        assert remote[k]["sensors"] == json.loads(json.dumps(local_s))
        assert remote[k]["truth"] == json.loads(json.dumps(local_t))
    assert remote[-1]["truth"]["actuators"]["main"] > 1.305  # the crane moved


def test_sensor_publication_matches_the_step_reply(node):
    session, _ = node
    sub = session.declare_subscriber("crane/t1/emulator/sensors", zenoh.handlers.RingChannel(1))
    time.sleep(0.3)
    ok, reply = request(session, "step", {})
    deadline = time.monotonic() + 5
    sample = None
    while sample is None and time.monotonic() < deadline:
        sample = sub.try_recv()
        time.sleep(0.01)
    assert ok and sample is not None
    assert json.loads(sample.payload.to_bytes()) == reply["sensors"]
    sub.undeclare()


@pytest.mark.parametrize(
    "name, args, message",
    [
        ("step", {"commands": [1, 2]}, "'commands' must be a list of 4 or 5 numbers"),
        ("reset", {"pose": {"main": 9.0}}, "reset refused: reset pose: main = 9 is outside"),
        ("fault", {"kind": "meteor"}, "unknown fault kind 'meteor'"),
        ("fault", {"kind": "sensor_freeze"}, "needs the argument 'channel'"),
        ("fault", {"kind": "sensor_freeze", "channel": "lidar"}, "unknown sensor channel 'lidar'"),
        ("launch", {}, "unknown request 'launch'"),
        # these two used to end the node (TypeError out of the request handler)
        ("fault", {"kind": "payload_impulse", "impulse": 5}, "at `$.impulse`"),
        ("fault", {"kind": "wind_gust", "force": 1}, "at `$.force`"),
        ("fault", {"kind": "wind_gust", "force": [1, 0, 0]}, "needs the argument 'duration_s'"),
        ("fault", {"kind": "valve_stuck", "actuator": "rudder"}, "unknown actuator 'rudder'"),
        ("fault", {"kind": "valve_slow", "actuator": "main", "factor": 0.5}, ">= 1.0"),
        ("step", {"commands": [0, 0, 0, 0, 7]}, "numbers in -1..1"),
        ("step", {"commands": [0, 0, 0, 0], "extra": 1}, "unknown field `extra`"),
        ("reset", {"alpha": "x"}, "Expected `float`, got `str` - at `$.alpha`"),
        ("reset", {"wire_length": 100.0}, "<= 60.0 - at `$.wire_length`"),
        ("info", {"x": 1}, "unknown field `x`"),
    ],
)
def test_bad_requests_get_clear_error_replies(node, name, args, message):
    session, _ = node
    ok, reply = request(session, name, args)
    assert not ok and message in reply["error"]


def test_fault_injection_reaches_the_sensors(node):
    session, _ = node
    assert request(session, "fault", {"kind": "sensor_dropout", "channel": "imu_beta"})[0]
    _, reply = request(session, "step", {})
    assert (
        reply["sensors"]["valid"]["imu_beta"] is False
        and reply["sensors"]["values"]["imu_beta"] is None
    )
    assert request(session, "fault", {"kind": "sensor_clear"})[0]
    _, reply = request(session, "step", {})
    assert reply["sensors"]["valid"]["imu_beta"] is True


def test_malformed_valve_messages_are_counted_and_ignored(node):
    session, proc = node
    _, before = request(session, "info")
    pub = session.declare_publisher("crane/t1/emulator/valves")
    bad = [
        b"not json",
        b"{}",
        b'{"seq": 1, "commands": "open"}',
        b'{"seq": 2, "commands": [1, 1, 1]}',
        b'{"seq": 3, "commands": [9, 0, 0, 0, 0]}',
        b'{"seq": 4, "commands": [0, 0, 0, 0], "x": 1}',
        b"[1, 2, 3]",
    ]
    for payload in bad:
        pub.put(payload)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        _, info = request(session, "info")
        if info["bad_commands"] - before["bad_commands"] == len(bad):
            break
        time.sleep(0.05)
    assert info["bad_commands"] - before["bad_commands"] == len(bad)
    assert proc.poll() is None
    pub.undeclare()


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=8,
)
_fault_kinds = st.sampled_from([*FAULT_KINDS, "meteor"])
_fault_args = st.fixed_dictionaries(
    {"kind": _fault_kinds},
    optional={
        "channel": st.sampled_from(["main_stroke", "lidar"]) | _json,
        "actuator": st.sampled_from(["main", "winch", "x"]) | _json,
        "factor": st.floats() | _json,
        "impulse": st.lists(st.floats(-100, 100), max_size=4) | _json,
        "force": st.lists(st.floats(-100, 100), max_size=4) | _json,
        "duration_s": st.floats() | _json,
    },
)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    name=st.sampled_from(["fault", "fault", "fault", "reset", "info", "step"]),
    args=_fault_args | _json,
)
def test_random_queries_each_get_one_reply_and_the_node_lives(node, name, args):
    """Hostile fault/reset/step queries: each gets exactly one reply, ok or an error that says
    why, and the node keeps serving."""
    session, proc = node
    payload = json.dumps(args, allow_nan=True)  # NaN and Infinity too: not JSON, refused
    replies = list(session.get(f"crane/t1/emulator/{name}", payload=payload, timeout=10.0))
    assert len(replies) == 1 and proc.poll() is None
    r = replies[0]
    if r.ok is None:
        assert json.loads(r.err.payload.to_bytes())["error"]


def test_node_serves_after_the_hostile_queries(node):
    session, proc = node
    for kind in ("sensor_clear", "supply_restore"):
        assert request(session, "fault", {"kind": kind})[0]
    for a in ACTUATORS:
        assert request(session, "fault", {"kind": "valve_free", "actuator": a})[0]
    ok, reply = request(session, "step", {})
    assert ok and all(reply["sensors"]["valid"].values())
    assert proc.poll() is None


def test_shutdown_request_stops_the_node(node):
    session, proc = node
    ok, _ = request(session, "shutdown")
    assert ok
    assert proc.wait(timeout=20) == 0


def test_realtime_node_follows_commands_and_goes_neutral_when_they_stop():
    proc, endpoint = start_node("--id", "rt1")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    try:
        sub = session.declare_subscriber(
            "crane/rt1/emulator/sensors", zenoh.handlers.RingChannel(1)
        )
        pub = session.declare_publisher(
            "crane/rt1/emulator/valves", congestion_control=zenoh.CongestionControl.BLOCK
        )

        def wait_for(pred, timeout=60.0):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                s = sub.try_recv()
                if s is not None and pred(json.loads(s.payload.to_bytes())):
                    return True
                time.sleep(0.005)
            return False

        assert wait_for(lambda m: m["tick"] > 5), "no sensor samples from the real-time node"
        seq = 0

        def opened(m):
            nonlocal seq
            seq += 1
            pub.put(json.dumps({"seq": seq, "commands": [0, 0.7, 0, 0, 0]}))
            return m["values"]["spool_main"] > 0.6

        assert wait_for(opened), "the spool did not follow the command"
        # commands stop: after the 0.1 s command timeout the spool returns to neutral
        assert wait_for(lambda m: abs(m["values"]["spool_main"]) < 0.01), "no command timeout"
        ok = next(iter(session.get("crane/rt1/emulator/info", timeout=5.0))).ok
        assert json.loads(ok.payload.to_bytes())["command_timeouts"] >= 1
        list(session.get("crane/rt1/emulator/shutdown", timeout=5.0))
        assert proc.wait(timeout=20) == 0
    finally:
        session.close()
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_realtime_node_stops_cleanly_on_a_signal(signum):
    """systemd stops a unit with SIGTERM, a terminal with SIGINT: either ends the node with
    exit code 0 and no traceback, even when the node inherited "ignore SIGINT" (as a
    background job of a non-interactive shell does)."""
    proc, _ = start_node(
        "--id", "sg1", preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)
    )
    try:
        assert proc.stdout.readline().startswith("emulator node"), proc.stderr.read()
        time.sleep(0.5)  # in its tick loop
        proc.send_signal(signum)
        assert proc.wait(timeout=20) == 0
        assert "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("attempt", range(5))
def test_lockstep_node_stops_cleanly_on_sigterm(attempt):
    """A lockstep node waits for requests; SIGTERM must still end it with exit code 0, every
    time (it used to sit in Zenoh's blocking recv(), and a thread left there at interpreter
    exit aborted with "FATAL: exception not rethrown", rc 134)."""
    proc, _ = start_node("--mode", "lockstep", "--id", f"ls{attempt}")
    try:
        assert proc.stdout.readline().startswith("emulator node"), proc.stderr.read()
        time.sleep(0.2 * attempt)  # at different moments of its wait
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        err = proc.stderr.read()
        assert "Traceback" not in err and "FATAL" not in err, err
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_stop_ends_a_node_thread_without_a_request(mode):
    """stop() from another thread ends run() promptly in either mode, with no query needed
    to wake it."""
    emu = CraneEmulator()
    for _ in range(3):
        node = EmulatorNode(emu, "st1", mode, (f"tcp/127.0.0.1:{free_port()}",))
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        time.sleep(1.0)  # the session is open and the node is waiting or ticking
        node.stop()
        thread.join(timeout=5)
        assert not thread.is_alive(), f"{mode} node did not stop"
        if mode == "realtime":
            assert node.timing is not None and node.timing.ticks > 10


def test_a_bad_auth_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "auth.yaml"
    bad.write_text("user: emulator\npassword_file: nowhere\n")
    for f in (tmp_path / "missing.yaml", bad):
        r = subprocess.run(
            [sys.executable, "-m", "runtime.cli", "emulator", "--auth", str(f)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 1 and r.stderr.startswith("crane emulator: "), r.stderr
        assert "Traceback" not in r.stderr


def test_node_runs_the_plant_it_is_given_and_names_it(tmp_path):
    """--plant FILE: the node's trajectory is the in-process emulator's on that plant (not
    the nominal one), and its --summary names the plant and its file."""
    from plant_emulator.params import load_emulator

    soft = tmp_path / "soft.yaml"  # the nominal plant with a far softer flex spring
    soft.write_text("base: nominal.yaml\nflexibility: {stiffness: 3.0e5}\n")
    summary = tmp_path / "emulator.json"
    proc, endpoint = start_node(
        "--mode", "lockstep", "--id", "pl1", "--plant", str(soft), "--summary", str(summary)
    )
    try:
        assert "plant soft" in proc.stdout.readline(), proc.stderr.read()
        session = zenoh.open(zenoh_config(connect=[endpoint]))
        try:
            deadline = time.monotonic() + 60
            while not list(session.liveliness().get("crane/pl1/emulator/alive", timeout=0.5)):
                assert time.monotonic() < deadline and proc.poll() is None, "node not up"

            def get(name: str, args: dict) -> dict:
                replies = list(
                    session.get(f"crane/pl1/emulator/{name}", payload=json.dumps(args), timeout=10)
                )
                assert len(replies) == 1 and replies[0].ok is not None, name
                return json.loads(replies[0].ok.payload.to_bytes())

            get("reset", {"payload_mass": 100.0, "seed": 3})
            remote = [get("step", {"commands": commands(k)}) for k in range(40)]
        finally:
            session.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    tips = {}
    for name, params in (("soft", load_emulator(soft)), ("nominal", None)):
        emu = CraneEmulator(params)
        emu.reset(payload_mass=100.0, seed=3)
        tips[name] = [list(emu.step(commands(k))[1].tip) for k in range(40)]
    assert [r["truth"]["tip"] for r in remote] == tips["soft"]
    assert tips["soft"] != tips["nominal"]
    s = json.loads(summary.read_text())
    assert s["plant"] == {"name": "soft", "file": str(soft.resolve())} and s["ticks"] == 40


def test_an_unknown_plant_is_a_one_line_error_also_under_the_old_flag_name():
    from plant_emulator.params import plant_names

    for flag in ("--plant", "--config"):
        r = subprocess.run(
            [sys.executable, "-m", "runtime.cli", "emulator", flag, "labb"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 1, r.stderr
        assert r.stderr == (
            f"crane emulator: --plant: 'labb': no such plant: not one of "
            f"{', '.join(plant_names())} and not a file\n"
        )
