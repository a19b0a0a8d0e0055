"""Every Zenoh session listens only where it is told (none when told none), and with
authentication on, Zenoh's access control keeps each identity to its role.

"Listens nowhere" is checked on the process itself: the TCP sockets in LISTEN state that it
holds (/proc/<pid>/fd and /proc/<pid>/net/tcp*), the same thing zenoh's default listener
(``tcp/[::]:0``, every interface, a random port) would add.
"""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import free_port

from config import CONFIG_DIR
from config.bus import for_opener, key, role_acl, zenoh_config

zenoh = pytest.importorskip("zenoh")
ROOT = Path(__file__).resolve().parent.parent


def listeners(pid: int | str = "self") -> set[tuple[str, int]]:
    """(address hex as in /proc, port) of every listening TCP socket the process holds."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = set()
    for proto in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]:
            f = line.split()
            if f[9] in inodes and f[3] == "0A":  # 0A: LISTEN
                addr, port = f[1].split(":")
                out.add((addr, int(port, 16)))
    return out


LOOPBACK = "0100007F"  # 127.0.0.1 as /proc/net/tcp writes it


def test_a_session_given_no_listen_endpoint_listens_nowhere():
    before = listeners()
    with zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{free_port()}"])):
        time.sleep(0.3)
        assert listeners() - before == set()  # zenoh's peer default would add tcp/[::]:<port>


def test_a_session_listens_only_on_its_endpoint():
    port = free_port()
    before = listeners()
    with zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])):
        time.sleep(0.3)
        assert listeners() - before == {(LOOPBACK, port)}


def test_a_bare_string_is_not_taken_for_a_list_of_endpoints():
    with pytest.raises(TypeError, match="sequence of endpoint strings"):
        zenoh_config(connect="tcp/127.0.0.1:7447")


def test_the_operator_client_listens_nowhere():
    from runtime.client import Client

    before = listeners()
    client = Client("hmf1", [f"tcp/127.0.0.1:{free_port()}"])
    try:
        time.sleep(0.3)
        assert listeners() - before == set()
    finally:
        client.close()


def test_every_session_in_the_code_is_opened_with_zenoh_config():
    """zenoh_config is the one place that decides where a session listens."""
    opened = []
    for p in ROOT.rglob("*.py"):
        rel = p.relative_to(ROOT)
        if rel.parts[0] in (".venv", "tests", "build") or rel.parts[0].startswith("."):
            continue
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if "zenoh.open(" in line:
                opened.append((str(rel), n, line.strip()))
    assert opened  # the scan found the sessions
    bad = [o for o in opened if not re.search(r"zenoh\.open\(zenoh_config\(", o[2])]
    assert bad == []


class FakeEmulator:
    """A stand-in for the emulator node: alive token and sensor samples every 10 ms."""

    def __init__(self, listen: str, extra: dict | None = None, value: float = 0.0) -> None:
        from contracts.emulator import CHANNELS

        self.session = zenoh.open(zenoh_config(listen=[listen], extra=extra))
        base = key("hmf1", "emulator")
        self.token = self.session.liveliness().declare_token(f"{base}/alive")
        self.pub = self.session.declare_publisher(f"{base}/sensors")
        self.channels = CHANNELS
        self.value = value
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        n = 0
        while not self.stop.is_set():
            msg = {
                "seq": n,
                "tick": n,
                "t": n * 0.01,
                "values": {ch: self.value for ch in self.channels},
                "valid": {ch: True for ch in self.channels},
            }
            self.pub.put(json.dumps(msg))
            n += 1
            time.sleep(0.01)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.session.close()


def test_crane_run_sil_listens_only_on_its_operator_endpoint(tmp_path):
    """Both sessions of `crane run` (commands and the Zenoh HAL): one listener, the one told."""
    emu_ep, rt_port = f"tcp/127.0.0.1:{free_port()}", free_port()
    cfg = tmp_path / "sil.yaml"
    cfg.write_text(
        f"controller: {CONFIG_DIR}/controllers/path_p_ff.yaml\n"
        "crane_id: hmf1\nclock: realtime\n"
        f'zenoh: {{listen: ["tcp/127.0.0.1:{rt_port}"]}}\n'
        f'hal: {{backend: zenoh, zenoh: {{connect: ["{emu_ep}"], stale_periods: 1000}}}}\n'
    )
    emu = FakeEmulator(emu_ep)
    run = subprocess.Popen(
        [sys.executable, "-m", "runtime.cli", "run", "--config", str(cfg)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        line = ""
        while "crane run:" not in line:  # printed once the HAL and the command server are up
            line = run.stdout.readline()
            assert line, run.stderr.read()
        assert listeners(run.pid) == {(LOOPBACK, rt_port)}
    finally:
        run.send_signal(signal.SIGINT)
        try:
            run.wait(timeout=20)
        except subprocess.TimeoutExpired:
            run.kill()
        emu.close()


# ---- the HAL session accepts sensors from the emulator identity only ----

ROLES = {"runtime": "runtime", "emulator": "emulator", "operator": "operator", "viewer": "viewer"}


@pytest.fixture(scope="module")
def creds(tmp_path_factory):
    d = tmp_path_factory.mktemp("creds")
    subprocess.run(
        ["sh", str(ROOT / "deploy/make-credentials.sh"), str(d), *ROLES],
        check=True,
        capture_output=True,
    )

    def auth(user: str, dictionary: bool = False) -> dict:
        e = {
            "transport/auth/usrpwd/user": user,
            "transport/auth/usrpwd/password": (d / f"zenoh-{user}.password").read_text().strip(),
        }
        if dictionary:
            e["transport/auth/usrpwd/dictionary_file"] = str(d / "zenoh-users.txt")
        return e

    return auth


def hal_extra(creds) -> dict:
    """What the factory hands the Zenoh HAL: the runtime's auth, turned for a link opener."""
    return for_opener({**creds("runtime", dictionary=True), "access_control": role_acl(ROLES)})


@pytest.mark.parametrize("acl", [True, False])
def test_a_non_emulator_identity_cannot_put_sensors_into_the_hal(creds, acl):
    """The HAL's session as the factory configures it, listening where told (here, so the
    impostor can link at all): the emulator's samples arrive, an operator's never do."""
    emu_ep, hal_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    extra = hal_extra(creds) if acl else creds("runtime", dictionary=True)
    emu = FakeEmulator(emu_ep, creds("emulator", dictionary=True), value=1.0)
    hal = zenoh.open(zenoh_config(listen=[hal_ep], connect=[emu_ep], extra=extra))
    imp = zenoh.open(zenoh_config(connect=[hal_ep], extra=creds("operator")))
    try:
        sensors = key("hmf1", "emulator", "sensors")
        seen = []
        hal.declare_subscriber(sensors, lambda s: seen.append(json.loads(s.payload.to_bytes())))
        deadline = time.monotonic() + 5
        while not (list(imp.info.peers_zid()) and seen) and time.monotonic() < deadline:
            time.sleep(0.05)
        fake = {"seq": 10**9, "tick": 0, "t": 0.0, "values": {"main_stroke": 9.0}, "valid": {}}
        for _ in range(20):
            imp.put(sensors, json.dumps(fake))
            time.sleep(0.02)
        time.sleep(0.3)
        assert seen and all(m["values"]["main_stroke"] == 1.0 for m in seen if acl)
        if acl:
            assert all(m["seq"] < 10**9 for m in seen)
        else:  # the control: without the ACL the same put does arrive
            assert any(m["seq"] == 10**9 for m in seen)
    finally:
        imp.close()
        hal.close()
        emu.close()
