"""Who may command the crane: with Zenoh authentication on, a session with a wrong or missing
credential gets no command through and sees no telemetry."""

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from config.bus import zenoh_config

zenoh = pytest.importorskip("zenoh")


def crane(*args):
    return subprocess.run(
        [sys.executable, "-m", "runtime.cli", *args], capture_output=True, text=True, timeout=60
    )


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    d = tmp_path_factory.mktemp("auth")
    subprocess.run(
        ["sh", "deploy/make-credentials.sh", str(d), "runtime", "operator"],
        check=True,
        capture_output=True,
    )
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    cfg = d / "run.yaml"
    cfg.write_text(
        f"controller: {__import__('config').CONFIG_DIR}/controllers/path_p_ff.yaml\n"
        "crane_id: hmf1\nclock: realtime\n"
        f'zenoh:\n  listen: ["{ep}"]\n'
        "  auth: {user: runtime, password_file: zenoh-runtime.password,\n"
        "         dictionary_file: zenoh-users.txt}\n"
        "hal: {backend: sim}\n"
    )
    run = subprocess.Popen(
        [sys.executable, "-m", "runtime.cli", "run", "--config", str(cfg)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    good = (
        "--connect",
        ep,
        "--user",
        "operator",
        "--password-file",
        str(d / "zenoh-operator.password"),
    )
    deadline = time.monotonic() + 120
    while crane("status", *good).returncode != 0:
        if time.monotonic() > deadline or run.poll() is not None:
            run.kill()
            err = run.stderr.read() if run.poll() is not None else ""
            pytest.fail(f"secured runtime did not come up: {err}")
        time.sleep(0.5)
    wrong = d / "wrong.password"
    wrong.write_text("not-the-password\n")
    yield {
        "ep": ep,
        "good": good,
        "wrong": ("--connect", ep, "--user", "operator", "--password-file", str(wrong)),
        "dir": d,
    }
    run.send_signal(signal.SIGINT)
    run.wait(timeout=20)


def test_configured_operator_commands_and_sees_state(secured):
    r = crane("status", *secured["good"], "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["state"] == "IDLE"
    pw = (secured["dir"] / "zenoh-operator.password").read_text().strip()
    extra = {"transport/auth/usrpwd/user": "operator", "transport/auth/usrpwd/password": pw}
    with zenoh.open(zenoh_config(connect=[secured["ep"]], extra=extra)) as s:
        sub = s.declare_subscriber("crane/hmf1/runtime/state", zenoh.handlers.RingChannel(1))
        time.sleep(1.0)
        assert sub.try_recv() is not None


@pytest.mark.parametrize("who", ["wrong", "missing"])
def test_wrong_or_missing_credential_gets_nothing(secured, who):
    args = secured["wrong"] if who == "wrong" else ("--connect", secured["ep"])
    for cmd in (("estop",), ("path", "start", "demo"), ("status",)):
        r = crane(*cmd, *args)
        assert r.returncode == 1 and "no runtime is listening" in r.stderr
    extra = {}
    if who == "wrong":
        extra = {"transport/auth/usrpwd/user": "operator", "transport/auth/usrpwd/password": "nope"}
    with zenoh.open(zenoh_config(connect=[secured["ep"]], extra=extra)) as s:
        sub = s.declare_subscriber("crane/hmf1/runtime/state", zenoh.handlers.RingChannel(1))
        time.sleep(1.5)
        assert sub.try_recv() is None
    # and nothing changed: the configured operator still sees an IDLE crane
    assert json.loads(crane("status", *secured["good"], "--json").stdout)["state"] == "IDLE"
