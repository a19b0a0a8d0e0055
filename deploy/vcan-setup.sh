#!/bin/sh
# Create and bring up the virtual CAN interface used for HIL on a Linux host with kernel CAN.
# Needs root. Usage: deploy/vcan-setup.sh [name]   (default vcan0)
# Used as is by the vcan HIL tests inside their PREEMPT_RT guest (tests/test_vcan_socketcan.py).
set -eu
name="${1:-vcan0}"
if [ "$(id -u)" != 0 ]; then
    echo "vcan-setup: needs root (ip link add)" >&2
    exit 1
fi
# vcan for the interface, can_raw for the sockets; most kernels also load them on demand
modprobe vcan 2>/dev/null || true
modprobe can_raw 2>/dev/null || true
if ! ip link show "$name" >/dev/null 2>&1; then
    if ! ip link add dev "$name" type vcan; then
        echo "vcan-setup: this kernel cannot create a vcan interface (no vcan module)" >&2
        exit 1
    fi
fi
ip link set up "$name"
ip -details link show "$name"
