"""The operator CLI's own mistakes and the runtime's absence are one line each, never a
traceback: bad arguments exit 2, a session not accepted or nobody answering exit 1, and the
message says which it was as far as the endpoint tells."""

import subprocess
import sys
import time

import pytest
from conftest import free_port

from config.bus import zenoh_config
from runtime.apps.client import main

zenoh = pytest.importorskip("zenoh")


def run(capsys, *argv, command: str = "status") -> tuple[int, str]:
    rc = main(command, list(argv))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return rc, err.strip()


def test_a_missing_password_file_is_one_line_and_exit_2(tmp_path):
    pw = str(tmp_path / "nope.password")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "runtime.cli",
            "status",
            "--user",
            "operator",
            "--password-file",
            pw,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr == (
        f"crane status: cannot read --password-file {tmp_path / 'nope.password'}: "
        "No such file or directory\n"
    )


def test_an_unreadable_or_empty_password_file_is_exit_2(tmp_path, capsys):
    rc, err = run(capsys, "--user", "operator", "--password-file", str(tmp_path))
    assert rc == 2 and err.endswith(f"cannot read --password-file {tmp_path}: Is a directory")
    (tmp_path / "empty").write_text("\n")
    rc, err = run(capsys, "--user", "operator", "--password-file", str(tmp_path / "empty"))
    assert rc == 2 and err.endswith("is empty")


@pytest.mark.parametrize(
    "argv, what",
    [
        (("--user", "operator"), "--user needs --password-file"),
        (("--password-file", "x"), "--password-file needs --user"),
    ],
)
def test_half_a_credential_is_exit_2(capsys, argv, what):
    rc, err = run(capsys, *argv)
    assert rc == 2 and err == f"crane status: {what}"


@pytest.mark.parametrize(
    "ep, what",
    [
        ("127.0.0.1:7450", "is not <protocol>/<address>"),
        ("tcp/127.0.0.1", "expected tcp/<host>:<port>"),
        ("tcp/localhost:0", "port 1-65535"),
        ("htpp/127.0.0.1:7450", "unknown protocol 'htpp'"),
    ],
)
def test_a_malformed_connect_endpoint_is_exit_2(capsys, ep, what):
    rc, err = run(capsys, "--connect", ep, command="estop")
    assert rc == 2 and err.startswith("crane estop: --connect: ") and what in err


def test_a_malformed_endpoint_in_the_environment_is_named(capsys, monkeypatch):
    monkeypatch.setenv("CRANE_ZENOH_CONNECT", "localhost:7450")
    rc, err = run(capsys)
    assert rc == 2 and err.startswith("crane status: CRANE_ZENOH_CONNECT: ")


def test_nothing_listening_is_said_so(capsys):
    ep = f"tcp/127.0.0.1:{free_port()}"
    rc, err = run(capsys, "--connect", ep)
    assert rc == 1
    assert err == (
        f"crane status: no runtime is listening at {ep} "
        "(could not join: nothing accepts connections)"
    )


@pytest.fixture
def secured_listener(tmp_path):
    """A session that takes only authenticated peers (no runtime behind it)."""
    (tmp_path / "users.txt").write_text("runtime:right\n")
    (tmp_path / "wrong.password").write_text("wrong\n")
    ep = f"tcp/127.0.0.1:{free_port()}"
    extra = {"transport/auth/usrpwd/dictionary_file": str(tmp_path / "users.txt")}
    with zenoh.open(zenoh_config(listen=[ep], extra=extra)):
        yield ep, tmp_path / "wrong.password"


@pytest.mark.parametrize("credential", ["wrong", "none"])
def test_a_refused_credential_is_not_called_an_absent_runtime(capsys, secured_listener, credential):
    ep, pw = secured_listener
    cred = ("--user", "runtime", "--password-file", str(pw)) if credential == "wrong" else ()
    rc, err = run(capsys, "--connect", ep, *cred, command="estop")
    assert rc == 1
    assert err.startswith(
        f"crane estop: could not join: authentication refused or no runtime at {ep}"
    )
    assert "check --user and --password-file" in err


def test_a_joined_peer_without_a_runtime_is_said_so(capsys):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(zenoh_config(listen=[ep])):
        rc, err = run(capsys, "--connect", ep)
    assert rc == 1
    assert err == (
        f"crane status: joined {ep} but no runtime is listening on crane/hmf1/runtime "
        "(another crane id, or this identity may not see the runtime)"
    )


def test_a_runtime_that_does_not_answer_is_told_from_an_absent_one(capsys):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(zenoh_config(listen=[ep])) as s:
        token = s.liveliness().declare_token("crane/hmf1/runtime/alive")
        t0 = time.monotonic()
        rc, err = run(capsys, "--connect", ep, command="estop")
        token.undeclare()
    assert rc == 1 and time.monotonic() - t0 < 15
    assert err.startswith("crane estop: the runtime on crane/hmf1/runtime did not answer 'estop'")
    assert "refused by its access control" in err
