#!/usr/bin/env bash
# Raises net.core.rmem_max to the receive buffer `dualarm launch --record` asks for
# (crates/launcher/src/record.rs RECEIVE_BUFFER; its tests check they agree and run this), so
# the kernel does not cap the recorder's socket buffer. Called by scripts/setup.sh. Never
# lowers it; quiet when it is already high enough; says so when it cannot raise it (not root
# and no sudo, or a read-only /proc/sys as in some containers). Not kept across a reboot:
# setup runs again, or add `net.core.rmem_max = 8388608` to /etc/sysctl.d/.
# Usage: rmem-max.sh [FILE] (FILE: /proc/sys/net/core/rmem_max; another for tests)
set -uo pipefail

WANTED=8388608
FILE="${1:-/proc/sys/net/core/rmem_max}"

if ! current="$(cat "$FILE" 2>/dev/null)" || ! [[ "$current" =~ ^[0-9]+$ ]]; then
    echo "setup: cannot read net.core.rmem_max ($FILE): the recorder's receive buffer may be capped" >&2
    exit 0
fi
if [ "$current" -ge "$WANTED" ]; then
    exit 0
fi
write() {
    if [ -w "$FILE" ] || [ "$(id -u)" -eq 0 ]; then tee "$FILE"
    elif command -v sudo >/dev/null; then sudo tee "$FILE"
    else return 1
    fi
}
if echo "$WANTED" | write >/dev/null 2>&1 && [ "$(cat "$FILE" 2>/dev/null)" = "$WANTED" ]; then
    echo "setup: raised net.core.rmem_max from $current to $WANTED bytes (the recorder's receive buffer)" >&2
else
    echo "setup: net.core.rmem_max is $current bytes, below the $WANTED the recorder asks for, and cannot be raised here (needs root and a writable /proc/sys): \`dualarm launch --record\` notes it in its summary; raise it with \`sudo sysctl -w net.core.rmem_max=$WANTED\`" >&2
fi
