"""Who may command the crane: with Zenoh authentication on, a session with a wrong or missing
credential gets no command through and sees no telemetry; an authenticated identity gets what
its role allows (Zenoh access control, default deny): a viewer reads but cannot command."""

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
        [sys.executable, "-m", "runtime.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    d = tmp_path_factory.mktemp("auth")
    subprocess.run(
        ["sh", "deploy/make-credentials.sh", str(d), "runtime", "operator", "viewer", "emulator"],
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

    def as_user(user):
        return (
            "--connect",
            ep,
            "--user",
            user,
            "--password-file",
            str(d / f"zenoh-{user}.password"),
        )

    yield {
        "ep": ep,
        "good": good,
        "as": as_user,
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
        assert r.returncode == 1
        # the session was not accepted, and the CLI says so rather than "no runtime"
        assert f"could not join: authentication refused or no runtime at {secured['ep']}" in (
            r.stderr
        )
    extra = {}
    if who == "wrong":
        extra = {"transport/auth/usrpwd/user": "operator", "transport/auth/usrpwd/password": "nope"}
    with zenoh.open(zenoh_config(connect=[secured["ep"]], extra=extra)) as s:
        sub = s.declare_subscriber("crane/hmf1/runtime/state", zenoh.handlers.RingChannel(1))
        time.sleep(1.5)
        assert sub.try_recv() is None
    # and nothing changed: the configured operator still sees an IDLE crane
    assert json.loads(crane("status", *secured["good"], "--json").stdout)["state"] == "IDLE"


def state(secured) -> str:
    r = crane("status", *secured["good"], "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["state"]


def test_a_viewer_reads_status_and_state_but_its_commands_have_no_effect(secured):
    viewer = secured["as"]("viewer")
    r = crane("status", *viewer, "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["state"] == "IDLE"
    assert crane("paths", *viewer).returncode == 0
    for cmd in (("estop",), ("path", "start", "demo"), ("reset",), ("path", "stop")):
        r = crane(*cmd, *viewer)
        assert r.returncode == 1 and "refused by its access control" in r.stderr
        assert state(secured) == "IDLE"  # refused by the runtime's ACL: never delivered
    pw = (secured["dir"] / "zenoh-viewer.password").read_text().strip()
    extra = {"transport/auth/usrpwd/user": "viewer", "transport/auth/usrpwd/password": pw}
    with zenoh.open(zenoh_config(connect=[secured["ep"]], extra=extra)) as s:
        sub = s.declare_subscriber("crane/hmf1/runtime/state", zenoh.handlers.RingChannel(1))
        time.sleep(1.0)
        assert sub.try_recv() is not None
        replies = list(
            s.get(
                "crane/hmf1/runtime/set_param",
                payload=json.dumps({"block": "x", "param": "y", "value": 1}),
                timeout=1.0,
            )
        )
        assert replies == []  # not even a refusal: the query never reached the runtime


def test_an_operator_commands(secured):
    op = secured["as"]("operator")
    assert crane("estop", *op).returncode == 0
    assert state(secured) == "ESTOP"
    assert crane("reset", *op).returncode == 0
    assert state(secured) == "IDLE"


def test_the_emulator_identity_gets_nothing_from_the_runtime(secured):
    r = crane("status", *secured["as"]("emulator"))
    assert r.returncode == 1
    assert crane("estop", *secured["as"]("emulator")).returncode == 1
    assert state(secured) == "IDLE"


# ---- the auth section of a run config ----


def write_auth(tmp_path, body: str):
    from config import Section, load_yaml

    subprocess.run(
        ["sh", "deploy/make-credentials.sh", str(tmp_path), "runtime", "operator", "ops2"],
        check=True,
        capture_output=True,
    )
    f = tmp_path / "auth.yaml"
    f.write_text(
        "user: runtime\npassword_file: zenoh-runtime.password\n"
        "dictionary_file: zenoh-users.txt\n" + body
    )
    return Section(load_yaml(f), f, "zenoh.auth"), f


def test_roles_map_identities_and_build_a_default_deny_acl(tmp_path):
    from config.bus import zenoh_auth

    sec, f = write_auth(tmp_path, "roles: {runtime: runtime, operator: operator, ops2: viewer}\n")
    acl = zenoh_auth(sec, f)["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert {s["id"]: s["usernames"] for s in acl["subjects"]} == {
        "runtime": ["runtime"],
        "operator": ["operator"],
        "viewer": ["ops2"],
    }
    viewer_queries = next(r for r in acl["rules"] if r["id"] == "viewer-ingress-query")["key_exprs"]
    assert viewer_queries == ["crane/*/runtime/paths", "crane/*/runtime/status"]


@pytest.mark.parametrize(
    "body, where, what",
    [
        ("", "zenoh.auth.roles", "without a role: ops2"),
        ("roles: {ops2: admin}\n", "zenoh.auth.roles.ops2", "expected one of"),
        (
            "roles: {ops2: viewer, ghost: viewer}\n",
            "zenoh.auth.roles.ghost",
            "not in the dictionary",
        ),
        ("roles: [viewer]\n", "zenoh.auth.roles", "expected a mapping"),
        ("role: {ops2: viewer}\n", "zenoh.auth", "role"),
    ],
)
def test_bad_auth_sections_name_file_and_key(tmp_path, body, where, what):
    from config import ConfigError
    from config.bus import zenoh_auth

    sec, f = write_auth(tmp_path, body)
    with pytest.raises(ConfigError) as e:
        zenoh_auth(sec, f)
    assert str(e.value).startswith(f"{f}: {where}") and what in str(e.value)


def test_an_unreadable_or_empty_password_file_is_a_config_error(tmp_path):
    from config import ConfigError
    from config.bus import zenoh_auth

    sec, f = write_auth(tmp_path, "roles: {ops2: viewer}\n")
    (tmp_path / "zenoh-runtime.password").write_text("\n")
    with pytest.raises(ConfigError, match=r"password_file: file .* is empty"):
        zenoh_auth(sec, f)
    (tmp_path / "zenoh-runtime.password").unlink()
    with pytest.raises(ConfigError, match=r"password_file: file .*: not found"):
        zenoh_auth(sec, f)


def test_identities_named_like_a_role_keep_it_beside_a_roles_mapping(tmp_path):
    from config.bus import zenoh_auth

    sec, f = write_auth(tmp_path, "roles: {ops2: viewer, operator: viewer}\n")
    subjects = zenoh_auth(sec, f)["access_control"]["subjects"]
    assert {s["id"]: s["usernames"] for s in subjects} == {
        "runtime": ["runtime"],
        "viewer": ["operator", "ops2"],  # the mapping overrides the name
    }


def test_an_auth_file_of_its_own_gives_the_same_session_config(tmp_path):
    """load_zenoh_auth: the auth section as a file of its own (for `crane emulator`)."""
    from config.bus import load_zenoh_auth, zenoh_auth

    sec, f = write_auth(tmp_path, "roles: {ops2: emulator}\n")
    assert load_zenoh_auth(f) == zenoh_auth(sec, f)
