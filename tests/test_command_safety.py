"""The operator boundary under attack: a live runtime (sim backend, real-time clock, its
command server on Zenoh over loopback) gets malformed, hostile and random requests. After
each, the server answers, the loop runs on, and an e-stop takes effect in the next tick."""

from __future__ import annotations

import json
import threading
import time

import pytest
from conftest import free_port
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from config import Section
from config.bus import zenoh_config
from runtime.core.chain import load_controller
from runtime.core.supervisor import State
from runtime.service.run_config import RunConfig
from runtime.service.runtime_service import RuntimeService

zenoh = pytest.importorskip("zenoh")

BASE = "crane/hmf1/runtime"
POSE = {"slew": 0.0, "main": 1.30, "knuckle": 1.90, "telescope": 2.0}


class Live:
    """A RuntimeService ticking in real time on its own thread, and a client session."""

    def __init__(self, cfg_file, out=None, paths_dir=None) -> None:
        ep = f"tcp/127.0.0.1:{free_port()}"
        hal = Section({"backend": "sim", "sim": {"pose": POSE}}, "test", "hal")
        rc = RunConfig("test", load_controller(cfg_file), "hmf1", "realtime", hal, [ep], {})
        self.session = zenoh.open(zenoh_config(listen=[ep]))
        self.svc = RuntimeService(rc, out, self.session, paths_dir=paths_dir)
        self.svc.telemetry.start()
        self.thread = threading.Thread(target=self.svc.loop.scheduler.run, args=(self.svc.tick,))
        self.thread.start()
        self.client = zenoh.open(zenoh_config(connect=[ep]))
        deadline = time.monotonic() + 20
        while self.query("status")[0] is None:
            assert time.monotonic() < deadline, "the command server did not come up"
            time.sleep(0.1)

    def query(self, name: str, payload: bytes | str = b"{}", timeout: float = 10.0):
        """(ok, body) of the runtime's reply; ok None when the runtime did not answer."""
        replies = list(self.client.get(f"{BASE}/{name}", payload=payload, timeout=timeout))
        if not replies:
            return None, None
        r = replies[0]
        sample = r.ok if r.ok is not None else r.err
        try:
            return r.ok is not None, json.loads(sample.payload.to_bytes())
        except ValueError:  # zenoh's own errors ("Timeout"): the runtime did not answer
            return None, {"error": sample.payload.to_string()}

    def ticks(self) -> int:
        return self.svc.loop.scheduler.timing.ticks

    def wait_ticks(self, n: int) -> None:
        target = self.ticks() + n
        deadline = time.monotonic() + 30
        while self.ticks() < target:
            assert self.thread.is_alive(), "the control loop ended"
            assert time.monotonic() < deadline, "the loop stopped ticking"
            time.sleep(0.01)

    def assert_estop_works(self) -> None:
        """E-stop answers, the state is ESTOP and the valves were sent neutral; then reset."""
        ok, body = self.query("estop")
        assert ok and body["state"] == "ESTOP", body
        self.wait_ticks(2)
        assert all(u == 0.0 for u in self.svc.loop.sent)
        ok, body = self.query("reset")
        assert ok, body
        self.wait_ticks(2)
        assert self.svc.loop.state is State.IDLE

    def close(self) -> None:
        self.svc.loop.scheduler.stop()
        self.thread.join(timeout=10)
        self.client.close()
        self.svc.close()
        self.session.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    from config import CONFIG_DIR

    lv = Live(CONFIG_DIR / "controllers" / "path_p_ff.yaml", tmp_path_factory.mktemp("run"))
    yield lv
    lv.close()


@pytest.mark.parametrize(
    "name, payload, reason",
    [
        ("reset", '{"kind": 1}', "unknown field `kind`"),
        ("path_start", json.dumps({"yaml": "points:\n  - {main: 1" + "0" * 400 + "}\n"}), ""),
        ("path_start", json.dumps({"yaml": "[" * 20000 + "]" * 20000}), ""),
        ("path_start", "[" * 20000, ""),
        ("set_param", json.dumps({"block": [1], "param": "kp", "value": 1}), "$.block"),
        ("set_param", json.dumps({"block": {"a": 1}, "param": "kp", "value": 1}), "$.block"),
        ("set_param", '{"block": "pff_main", "param": "kp", "value": 1' + "0" * 400 + "}", ""),
        ("set_param", '{"block": "pff_main", "param": "kp", "value": 1e400}', ""),
        ("path_start", json.dumps({"name": "../run/target_can0"}), "$.name"),
        ("path_start", json.dumps({"name": "/etc/passwd"}), "$.name"),
        ("path_start", b"\xff\xfe\x00garbage", ""),
        ("status", "[]", ""),
        ("launch", "{}", "unknown request"),
    ],
)
def test_a_malformed_request_is_answered_and_the_stop_still_works(live, name, payload, reason):
    ok, body = live.query(name, payload)
    assert ok is False, f"{name} {payload[:60]!r} was not refused: {body}"
    assert reason in body["error"]
    live.wait_ticks(3)
    assert live.svc.loop.fault is None  # a refused request changes nothing
    ok, body = live.query("status")
    assert ok and body["state"] == "IDLE"
    live.assert_estop_works()


def test_an_estop_with_any_payload_stops(live):
    ok, body = live.query("estop", b"\x00{not json")
    assert ok and body["state"] == "ESTOP"
    assert live.query("reset")[0]


def test_a_path_over_the_point_cap_is_refused_and_changes_nothing(live):
    points = "".join("  - {main: 1.40}\n  - {main: 1.35}\n" for _ in range(33))  # 66 points
    ok, body = live.query("path_start", json.dumps({"yaml": "points:\n" + points}))
    assert ok is False and "at most 64" in body["error"]
    assert live.query("status")[1]["state"] == "IDLE"


def test_a_request_over_the_size_cap_is_refused_before_it_is_parsed(live):
    points = "".join("  - {main: 1.40}\n  - {main: 1.35}\n" for _ in range(50_000))
    ok, body = live.query("path_start", json.dumps({"yaml": "points:\n" + points}))
    assert ok is False and "exceeds" in body["error"]
    assert live.query("status")[1]["state"] == "IDLE"


def test_a_wildcard_query_is_not_an_estop(live):
    replies = list(live.client.get("crane/hmf1/**", payload=b"{}", timeout=5.0))
    assert replies  # answered (status among them), but nothing stopped
    live.wait_ticks(3)
    assert live.svc.loop.state is State.IDLE


def test_set_param_is_validated_off_the_loop_and_applied(live):
    ok, body = live.query("set_param", json.dumps({"block": "pff_main", "param": "kp", "value": 2}))
    assert ok, body
    ok, body = live.query(
        "set_param", json.dumps({"block": "pff_main", "param": "kp", "value": -1})
    )
    assert ok is False and "kp" in body["error"]
    ok, body = live.query(
        "set_param", json.dumps({"block": "pff_main", "param": "kp", "value": True})
    )
    assert ok is False


# ---- fuzz: random requests at the live server ----
JSON = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)
NAMES = st.sampled_from(
    ["path_start", "path_stop", "reset", "set_param", "status", "paths", "nope", "estop"]
)
KEYS = st.sampled_from(["name", "yaml", "source", "block", "param", "value", "kind", "points"])


@st.composite
def payloads(draw):
    kind = draw(st.integers(0, 2))
    if kind == 0:
        return draw(st.binary(max_size=200))
    if kind == 1:
        return json.dumps(draw(JSON)).encode()
    return json.dumps(draw(st.dictionaries(KEYS, JSON, max_size=4))).encode()


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(name=NAMES, payload=payloads())
def test_fuzz_every_request_is_answered_and_the_loop_lives(live, name, payload):
    ok, _ = live.query(name, payload)
    assert ok is not None, f"no answer to {name} {payload[:80]!r}"
    assert live.thread.is_alive()
    if name == "estop":
        assert live.svc.loop.state is State.ESTOP
    st_ok, status = live.query("status")
    assert st_ok and live.svc.server.problem() is None
    if status["state"] != "IDLE":  # bring it back for the next example, and check the stop
        live.query("estop")
        assert live.svc.loop.state is State.ESTOP
        assert live.query("reset")[0]
    assert live.svc.server.internal_errors == 0, live.svc.server.last_internal_error


def test_after_the_fuzz_the_stop_works_and_nothing_faulted(live):
    live.assert_estop_works()
    assert live.svc.server.internal_errors == 0


# ---- supervision of the command server ----
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_dead_command_thread_latches_a_fault_with_the_valves_neutral(tmp_path, monkeypatch):
    from config import CONFIG_DIR

    lv = Live(CONFIG_DIR / "controllers" / "path_p_ff.yaml", tmp_path / "run")
    try:

        def die(name, payload):  # what no handler catches: the thread ends
            raise SystemExit("simulated death of the server thread")

        monkeypatch.setattr("runtime.service.command_server.decode_request", die)
        lv.query("status", timeout=1.0)  # kills the commands thread; no answer comes
        deadline = time.monotonic() + 10
        while lv.svc.loop.fault is None:
            assert time.monotonic() < deadline, "the dead server was not noticed"
            time.sleep(0.02)
        assert "commands thread stopped" in lv.svc.loop.fault
        lv.wait_ticks(2)
        assert all(u == 0.0 for u in lv.svc.loop.sent)
        ok, body = lv.query("estop")  # the e-stop has its own thread and still works
        assert ok and body["state"] == "ESTOP"
    finally:
        lv.close()


def test_a_command_the_loop_never_took_is_reported_as_not_done_and_never_applies(tmp_path):
    """The client is told "nothing changed" only when the command was withdrawn untaken."""
    from config import CONFIG_DIR

    lv = Live(CONFIG_DIR / "controllers" / "path_p_ff.yaml", tmp_path / "run")
    try:
        lv.svc.loop.scheduler.stop()  # the loop stops taking commands
        lv.thread.join(timeout=10)
        ok, body = lv.query("path_start", json.dumps({"name": "demo"}))
        assert ok is False and "nothing changed" in body["error"]
        lv.thread = threading.Thread(target=lv.svc.loop.scheduler.run, args=(lv.svc.tick,))
        lv.thread.start()
        lv.wait_ticks(5)
        assert lv.svc.loop.state is State.IDLE  # it never took effect later either
    finally:
        lv.close()


def test_a_path_name_resolves_only_inside_the_paths_folder(tmp_path):
    """A symlink in the paths folder that leads out of it is not followed."""
    from config import CONFIG_DIR

    folder, outside = tmp_path / "paths", tmp_path / "elsewhere.yaml"
    folder.mkdir()
    outside.write_text("points:\n  - {main: 1.40}\n")
    (folder / "inside.yaml").write_text("points:\n  - {main: 1.40}\n")
    (folder / "escape.yaml").symlink_to(outside)
    lv = Live(CONFIG_DIR / "controllers" / "path_p_ff.yaml", tmp_path / "run", paths_dir=folder)
    try:
        ok, body = lv.query("path_start", json.dumps({"name": "escape"}))
        assert ok is False and "unknown path 'escape'" in body["error"]
        assert "points" not in body["error"]  # nothing of the file's content comes back
        assert lv.query("paths")[1]["paths"] == ["inside"]
        ok, body = lv.query("path_start", json.dumps({"name": "inside"}))
        assert ok, body
    finally:
        lv.close()


def test_a_request_that_waited_too_long_in_the_queue_is_answered_not_executed(
    tmp_path, monkeypatch
):
    """Requests an operator's CLI has given up on must not start a path later."""
    from config import CONFIG_DIR
    from runtime.service import command_server

    lv = Live(CONFIG_DIR / "controllers" / "path_p_ff.yaml", tmp_path / "run")
    try:
        real = command_server.decode_request

        def slow(name, payload):  # the first request holds the server thread for 3 s
            if name == "paths":
                time.sleep(3.0)
            return real(name, payload)

        monkeypatch.setattr(command_server, "decode_request", slow)
        blocker = threading.Thread(target=lv.query, args=("paths",))
        blocker.start()
        time.sleep(0.3)
        ok, body = lv.query("path_start", json.dumps({"name": "demo"}), timeout=10.0)
        blocker.join()
        assert ok is False and "expired in the queue" in body["error"], body
        lv.wait_ticks(5)
        assert lv.svc.loop.state is State.IDLE
    finally:
        lv.close()
