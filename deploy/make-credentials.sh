#!/bin/sh
# Create the Zenoh credentials of a deployment: a random password per identity, the
# dictionary the runtime checks peers against, and one password file per identity.
# Usage: deploy/make-credentials.sh [dir] [identity ...]
#   default: /etc/crane runtime operator viewer (add emulator for a SIL/HIL set-up)
# An identity named like a role (runtime, emulator, operator, viewer) has that role; give any
# other name its role in the run config (zenoh.auth.roles), or the runtime refuses to start.
set -eu
dir="${1:-/etc/crane}"
[ $# -gt 0 ] && shift
ids="${*:-runtime operator viewer}"
for id in $ids; do
    case "$id" in
        *[!A-Za-z0-9_.-]*|'') echo "make-credentials: bad identity '$id' (letters, digits, _ . -)" >&2; exit 2 ;;
    esac
done
umask 077
mkdir -p "$dir"
: > "$dir/zenoh-users.txt"
for id in $ids; do
    pw=$(head -c 24 /dev/urandom | base64 | tr -d '/+=')
    printf '%s:%s\n' "$id" "$pw" >> "$dir/zenoh-users.txt"
    printf '%s\n' "$pw" > "$dir/zenoh-$id.password"
done
echo "wrote $dir/zenoh-users.txt and a password file per identity: $ids"
