#!/bin/sh
# Runs inside the PREEMPT_RT guest (virtme-ng, root): mounts the host folders Python reads
# with 9p cache=loose (the guest's root is 9p without a cache: every import re-reads the host,
# about 7x slower), brings loopback up and runs the vcan scenario, whose logs end up in OUT,
# the only host folder the guest may write.
# Usage: guest.sh OUT PYTHON SCENARIO_ARGS... -- TAG=DIR...
set -u
out="$1"
py="$2"
shift 2
exec >"$out/guest.log" 2>&1
echo "guest script started $(date +%s.%N)"
uname -a
args=""
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
    args="$args $1"
    shift
done
[ $# -gt 0 ] && shift
for spec in "$@"; do
    tag="${spec%%=*}"
    dir="${spec#*=}"
    mount -t 9p -o trans=virtio,version=9p2000.L,cache=loose,msize=512000,ro "$tag" "$dir" \
        || echo "mount of $dir ($tag) with cache=loose failed: reading it uncached"
done
ip link set lo up
# CAN sockets buffer about 300 frames by default: a process the emulated CPU stalls for a
# second would lose frames (then counter jumps). 4 MiB holds thousands; only in this guest.
sysctl -q -w net.core.rmem_max=4194304 net.core.rmem_default=4194304
here="$(dirname "$0")"
# The run writes to the guest's own tmpfs and is copied out at the end: OUT is a 9p mount
# with sync writes, where the telemetry writer's and the loggers' writes cost the emulated
# CPU more than the loop itself.
work=/run/crane-vcan
mkdir -p "$work"
# shellcheck disable=SC2086 # the scenario's arguments, split on purpose
"$py" "$here/scenario.py" --out "$work" $args >"$work/scenario.log" 2>&1
rc=$?
cp -r "$work/." "$out/"
echo "$rc" >"$out/scenario.rc"
echo "guest script done rc=$rc $(date +%s.%N)"
