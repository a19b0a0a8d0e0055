#!/bin/sh
# Create and bring up the virtual CAN interface used for HIL on a Linux host with kernel CAN.
# Needs root. Usage: deploy/vcan-setup.sh [name]   (default vcan0)
set -eu
name="${1:-vcan0}"
modprobe vcan 2>/dev/null || true
if ! ip link show "$name" >/dev/null 2>&1; then
    ip link add dev "$name" type vcan
fi
ip link set up "$name"
ip -details link show "$name"
