"""`crane doctor` on this host: its PREEMPT_RT, SocketCAN and CAN-interface lines match what
the kernel itself says (the same checks in the PREEMPT_RT guest: tests/test_vcan_socketcan.py).
"""

import json
import platform
import socket
import subprocess
import sys
from pathlib import Path


def doctor() -> dict[str, dict]:
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli", "doctor", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return {c["check"]: c for c in json.loads(r.stdout)}


def test_doctor_tells_this_kernel_as_it_is():
    checks = doctor()
    rt_file = Path("/sys/kernel/realtime")
    rt = (rt_file.exists() and rt_file.read_text().strip() == "1") or (
        "PREEMPT_RT" in platform.version()
    )
    assert checks["PREEMPT_RT kernel"]["ok"] is rt
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        can = True
    except (OSError, AttributeError):
        can = False
    assert checks["SocketCAN"]["ok"] is can
    if not can:
        assert checks["SocketCAN"]["found"].startswith("not available")
    nets = [n.name for n in Path("/sys/class/net").glob("*") if (n / "type").read_text() == "280\n"]
    if nets:
        assert {f"CAN interface {n}" for n in nets} <= set(checks)
    else:  # no CAN interface: said, not left out
        assert checks["CAN interfaces"] == {
            **checks["CAN interfaces"],
            "ok": False,
            "found": "none",
        }
