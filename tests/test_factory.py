"""Mistakes in a run config's hal: section are one-line ConfigErrors naming file and key."""

import subprocess
import sys

import pytest

from config import CONFIG_DIR, ConfigError, Section
from contracts.can_frames import DEFAULT_DBC
from contracts.hal import HalContext
from io_drivers.factory import make_hal


def hal(tmp_path, data: dict) -> Section:
    return Section(data, tmp_path / "run.yaml", "hal")


def expect(tmp_path, data: dict, where: str, what: str) -> None:
    with pytest.raises(ConfigError) as e:
        make_hal(hal(tmp_path, data))
    msg = str(e.value)
    assert msg.startswith(f"{tmp_path / 'run.yaml'}: {where}: "), msg
    assert what in msg and "\n" not in msg


@pytest.mark.parametrize("name", ["connect", "listen"])
def test_zenoh_endpoints_given_as_a_string_are_refused(tmp_path, name):
    z = {name: "tcp/127.0.0.1:7447"}  # once a tuple of 18 one-character "endpoints"
    expect(tmp_path, {"backend": "zenoh", "zenoh": z}, f"hal.zenoh.{name}", "list of endpoints")


@pytest.mark.parametrize(
    "ep, what",
    [
        ("127.0.0.1:7447", "not <protocol>/<address>"),
        ("tcp/127.0.0.1", "<host>:<port>"),
        ("tcp/127.0.0.1:99999", "port 1-65535"),
        ("tpc/127.0.0.1:7447", "unknown protocol 'tpc'"),
        (7447, "expected an endpoint string"),
    ],
)
def test_a_malformed_zenoh_endpoint_is_refused(tmp_path, ep, what):
    data = {"backend": "zenoh", "zenoh": {"connect": ["tcp/127.0.0.1:7447", ep]}}
    expect(tmp_path, data, "hal.zenoh.connect[1]", what)


def test_a_zenoh_hal_without_any_endpoint_is_refused(tmp_path):
    expect(tmp_path, {"backend": "zenoh", "zenoh": {}}, "hal.zenoh.connect", "emulator node")


def test_the_zenoh_hal_gets_the_run_configs_auth_for_a_link_opener(tmp_path, monkeypatch):
    import io_drivers.zenoh_hal
    from config.bus import role_acl

    got = {}
    monkeypatch.setattr(io_drivers.zenoh_hal, "ZenohHal", lambda **kw: got.update(kw))
    roles = {"runtime": "runtime", "emulator": "emulator", "viewer": "viewer"}
    extra = {"transport/auth/usrpwd/user": "runtime", "access_control": role_acl(roles)}
    data = {"backend": "zenoh", "zenoh": {"connect": ["tcp/127.0.0.1:7447"]}}
    make_hal(hal(tmp_path, data), HalContext(zenoh_extra=extra))
    assert got["connect"] == ("tcp/127.0.0.1:7447",) and got["listen"] == ()
    acl = got["zenoh_extra"]["access_control"]
    assert got["zenoh_extra"]["transport/auth/usrpwd/user"] == "runtime"
    assert acl["default_permission"] == "allow"  # its link to the emulator is not authenticated
    assert acl["subjects"] == [{"id": "not-emulator", "usernames": ["runtime", "viewer"]}]
    assert any("crane/*/emulator/sensors" in r["key_exprs"] for r in acl["rules"])
    make_hal(hal(tmp_path, data))  # no authentication: nothing added
    assert got["zenoh_extra"] is None


def test_a_missing_dbc_file_is_refused(tmp_path):
    data = {"backend": "can", "can": {"interface": "virtual", "channel": "x", "dbc": "no.dbc"}}
    expect(tmp_path, data, "hal.can.dbc", f"DBC file {tmp_path / 'no.dbc'} not found")


def test_a_malformed_dbc_file_is_refused(tmp_path):
    (tmp_path / "bad.dbc").write_text("this is not a DBC file {{{\n")
    data = {"backend": "can", "can": {"interface": "virtual", "channel": "x", "dbc": "bad.dbc"}}
    expect(tmp_path, data, "hal.can.dbc", "cannot load DBC file")


def test_a_dbc_file_beside_the_run_config_is_found(tmp_path):
    (tmp_path / "crane.dbc").write_text((DEFAULT_DBC).read_text())
    data = {"backend": "can", "can": {"interface": "virtual", "channel": "fx", "dbc": "crane.dbc"}}
    h = make_hal(hal(tmp_path, data))
    h.bus.shutdown()


@pytest.mark.parametrize(
    "options, where, what",
    [
        ([{"port": 1}], "hal.can.options", "expected a mapping"),
        ("port=1", "hal.can.options", "expected a mapping"),
        ({"port": [1, 2]}, "hal.can.options.port", "expected a string, number or true/false"),
        ({"port": {"a": 1}}, "hal.can.options.port", "expected a string, number"),
        ({1: 2}, "hal.can.options", "not a python-can keyword"),
    ],
)
def test_can_options_of_the_wrong_type_are_refused(tmp_path, options, where, what):
    data = {"backend": "can", "can": {"interface": "virtual", "channel": "x", "options": options}}
    expect(tmp_path, data, where, what)


@pytest.mark.parametrize(
    "pose, what",
    [
        ([0.0, 1.3, 1.9, 2.0], "must be a mapping"),
        ("slew: 0", "must be a mapping"),
        ({"slw": 0.0}, "unknown actuator 'slw'"),
        ({"main": "1.3"}, "main must be a number"),
    ],
)
def test_a_sim_pose_that_is_not_a_mapping_of_positions_is_refused(tmp_path, pose, what):
    expect(tmp_path, {"backend": "sim", "sim": {"pose": pose}}, "hal.sim.pose", what)


def test_crane_run_says_it_in_one_line(tmp_path):
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        f"controller: {CONFIG_DIR}/controllers/path_p_ff.yaml\n"
        'hal: {backend: zenoh, zenoh: {connect: "tcp/127.0.0.1:7447"}}\n'
        "zenoh: {listen: []}\n"
    )
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli", "run", "--config", str(cfg)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip() == (
        f"crane run: {cfg}: hal.zenoh.connect: expected a list of endpoints, "
        "got 'tcp/127.0.0.1:7447'"
    )
