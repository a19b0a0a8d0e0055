#!/bin/sh
# Installs what the vcan HIL tests need to boot their PREEMPT_RT guest on a host without
# SocketCAN (tests/test_vcan_socketcan.py, tests/vcan_guest/): qemu, Debian's real-time kernel,
# busybox for virtme-ng's initramfs, can-utils for candump. virtme-ng itself comes from PyPI
# with the project's dev extra.
# Never fails: without root or apt-get it says what is missing and exits 0, and the vcan tests
# skip naming it. A machine with a boot loader (grub, EFI) gets no kernel behind its owner's
# back (the new kernel could become its default): there it only prints the command, unless
# CRANE_VCAN_PROVISION=1. Usage: deploy/vcan-guest-provision.sh
set -u
need=""
command -v qemu-system-x86_64 >/dev/null 2>&1 || need="$need qemu-system-x86"
ls /boot/vmlinuz-*-rt-* >/dev/null 2>&1 || need="$need linux-image-rt-amd64"
command -v busybox >/dev/null 2>&1 || need="$need busybox-static"
command -v candump >/dev/null 2>&1 || need="$need can-utils"
if [ -z "$need" ]; then
    echo "vcan guest: qemu, the RT kernel, busybox and candump are installed"
    exit 0
fi
say() { echo "vcan guest: $*; the vcan tests will skip and say what is missing"; }
if [ "$(uname -m)" != x86_64 ]; then
    say "not installing$need: the guest set-up is for x86_64 hosts"
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    say "cannot install$need (needs root and apt-get)"
    exit 0
fi
if [ "${CRANE_VCAN_PROVISION:-}" != 1 ] && case "$need" in *linux-image*) true ;; *) false ;; esac &&
    { [ -d /boot/grub ] || [ -d /boot/efi/EFI ] || [ -e /etc/default/grub ]; }; then
    say "this machine has a boot loader: run 'apt-get install$need' yourself \
(or CRANE_VCAN_PROVISION=1 $0)"
    exit 0
fi
echo "vcan guest: installing$need"
export DEBIAN_FRONTEND=noninteractive
# shellcheck disable=SC2086 # one word per package
if timeout 900 apt-get update -q >/dev/null &&
    timeout 900 apt-get install -y -q --no-install-recommends $need >/dev/null; then
    echo "vcan guest: installed$need"
else
    say "apt-get could not install$need"
fi
exit 0
