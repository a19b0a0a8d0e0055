"""Where the vcan scenario can run, and booting the PREEMPT_RT guest that runs it.

A host whose kernel has SocketCAN (AF_CAN) runs tests/vcan_guest/scenario.py itself, as root.
Elsewhere Debian's real-time kernel boots under qemu (virtme-ng: the host's root filesystem
shared read-only into the guest, one folder of the test's writable) and the scenario runs in
there. ``guest_reason()`` names exactly what is missing for that; deploy/vcan-guest-provision.sh
installs the Debian packages, and virtme-ng comes with the project's dev extra.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
PROVISION = "deploy/vcan-guest-provision.sh"
GUEST_MEMORY = "2G"
GUEST_CPUS = 2


def host_socketcan_reason() -> str | None:
    """None when this host can run the scenario itself: root and a kernel with AF_CAN."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as exc:
        return f"this kernel has no SocketCAN (socket(AF_CAN, SOCK_RAW) failed: {exc})"
    if os.geteuid() != 0:
        return "creating vcan0 with deploy/vcan-setup.sh needs root"
    if shutil.which("candump") is None:
        return f"candump (Debian package can-utils) is not installed: run {PROVISION}"
    return None


def _version_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def rt_kernel() -> Path | None:
    """The newest real-time kernel image in /boot whose modules are installed."""
    found = [
        k
        for k in Path("/boot").glob("vmlinuz-*-rt-*")
        if (Path("/lib/modules") / k.name.removeprefix("vmlinuz-") / "kernel").is_dir()
    ]
    return max(found, key=_version_key) if found else None


def vng_path() -> str | None:
    beside = Path(sys.executable).parent / "vng"  # the venv's, from the dev extra
    return str(beside) if beside.exists() else shutil.which("vng")


def kvm_usable() -> bool:
    """KVM only with hardware virtualisation; /dev/kvm alone is not enough (the boot hangs)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    hw = re.search(r"\b(vmx|svm)\b", flags) is not None
    return hw and os.access("/dev/kvm", os.R_OK | os.W_OK)


def guest_reason() -> str | None:
    """None when the guest can boot here; otherwise every missing piece, in one line."""
    missing = []
    if os.geteuid() != 0:
        missing.append("root (virtme-ng shares the host root and the guest runs as root)")
    if shutil.which("qemu-system-x86_64") is None:
        missing.append("qemu-system-x86_64 (Debian package qemu-system-x86)")
    if rt_kernel() is None:
        missing.append("a PREEMPT_RT kernel in /boot with its modules (linux-image-rt-amd64)")
    if shutil.which("busybox") is None:
        missing.append("busybox for virtme-ng's initramfs (busybox-static)")
    if shutil.which("candump") is None:
        missing.append("candump (can-utils)")
    if vng_path() is None:
        missing.append("vng (virtme-ng, in the dev extra: pip install -e '.[dev]')")
    if not missing:
        return None
    return f"no SocketCAN here and the PREEMPT_RT guest cannot boot: missing {'; '.join(missing)}"


def _cached_mounts() -> list[tuple[str, Path]]:
    """Host folders Python reads, to mount again with 9p cache=loose inside the guest."""
    dirs = [ROOT, Path(sys.base_prefix).resolve()]
    out: list[tuple[str, Path]] = []
    for i, d in enumerate(dirs):
        # never over a folder the guest's own overlays hold (/usr, /etc...), nor twice
        if d.parts[1:2] in (("usr",), ("etc",), ("lib",), ("var",), ("tmp",)):
            continue
        if any(d.is_relative_to(o) for _, o in out):
            continue
        out.append((f"crane_ro{i}", d))
    return out


def guest_command(out: Path, scenario_args: list[str]) -> list[str]:
    kernel = rt_kernel()
    assert kernel is not None, guest_reason()
    mounts = _cached_mounts()
    qemu = " ".join(
        f"-fsdev local,id={tag},path={d},security_model=none,readonly=on,multidevs=remap "
        f"-device virtio-9p-pci,fsdev={tag},mount_tag={tag}"
        for tag, d in mounts
    )
    script = " ".join(
        ["sh", str(HERE / "guest.sh"), str(out), sys.executable, *scenario_args, "--"]
        + [f"{tag}={d}" for tag, d in mounts]
    )
    cmd = [str(vng_path())]
    if not kvm_usable():
        cmd.append("--disable-kvm")
    cmd += ["--run", str(kernel), "--user", "root", "-m", GUEST_MEMORY]
    cmd += ["--cpus", str(GUEST_CPUS), "--rwdir", str(out)]  # the guest writes only there
    if qemu:
        cmd.append(f"--qemu-opts={qemu}")
    return [*cmd, "--exec", script]


def run_guest(out: Path, scenario_args: list[str], timeout_s: float) -> dict:
    """Boot the guest, run the scenario into ``out``; the guest's own times and exit codes.

    The guest has no network device (qemu -net none): only its loopback.
    """
    out.mkdir(parents=True, exist_ok=True)
    cmd = guest_command(out, scenario_args)
    (out / "vng-command.txt").write_text(" ".join(cmd) + "\n")
    # vng runs virtme-run, a script beside it
    env = {**os.environ, "PATH": f"{Path(cmd[0]).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    t0 = time.time()
    with open(out / "vng.log", "w") as log:
        p = subprocess.Popen(
            cmd,
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its qemu is ended with it on a timeout
        )
        try:
            rc = p.wait(timeout=timeout_s)
            timed_out = False
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            rc = p.wait()
            timed_out = True
    elapsed = time.time() - t0
    started = None
    guest_log = out / "guest.log"
    if guest_log.exists():
        m = re.search(r"guest script started (\d+\.\d+)", guest_log.read_text())
        started = float(m.group(1)) if m else None
    rc_file = out / "scenario.rc"
    return {
        "vng_rc": rc,
        "timed_out": timed_out,
        "elapsed_s": elapsed,
        "boot_s": None if started is None else started - t0,
        "scenario_rc": int(rc_file.read_text()) if rc_file.exists() else None,
        "kvm": kvm_usable(),
    }


if __name__ == "__main__":  # a manual run: python tests/vcan_guest/boot.py OUT [ARGS...]
    import json

    print(json.dumps(run_guest(Path(sys.argv[1]).resolve(), sys.argv[2:], 600), indent=2))
