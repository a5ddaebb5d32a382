#!/usr/bin/env bash
# Installs what dualarm needs on a Debian/Ubuntu machine and enables loopback multicast.
# Idempotent and quiet when everything is already there. Needs root (or sudo) only for
# what is missing.
set -euo pipefail

PACKAGES=(liblcm-dev liblcm-bin liblcm-java libglib2.0-dev libclang-dev pkg-config
          default-jdk-headless python3 fontconfig fonts-dejavu-core iproute2 nftables procps)

as_root() {
    if [ "$(id -u)" -eq 0 ]; then "$@"
    elif command -v sudo >/dev/null; then sudo "$@"
    else echo "setup: need root for: $*" >&2; exit 1
    fi
}

missing=()
for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}" >&2
    as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# LCM's udpm:// provider needs multicast; on loopback that is off by default
# (liblcm then fails with "LCM self test failed").
if ! ip link show lo | grep -q MULTICAST; then
    echo "setup: enabling multicast on lo" >&2
    as_root ip link set lo multicast on
fi
if ! ip route show table all 224.0.0.0/4 2>/dev/null | grep -q "dev lo"; then
    echo "setup: routing 224.0.0.0/4 via lo" >&2
    as_root ip route add 224.0.0.0/4 dev lo
fi

# The recorder (dualarm launch --record) asks for an 8 MiB socket receive buffer, which the
# kernel caps at net.core.rmem_max: raised when it can be, said when not.
"$(dirname "$0")/rmem-max.sh"

if ! cargo nextest --version >/dev/null 2>&1; then
    echo "setup: installing cargo-nextest" >&2
    cargo install --locked cargo-nextest >/dev/null
fi

# The Foxglove reference readers of tests/foxglove.rs, pinned: the WebSocket protocol's client
# (npm, tests/foxglove-client/package-lock.json) and the MCAP reader for Python (PyPI,
# tests/foxglove-client/requirements.txt), both inside tests/foxglove-client/.
FOXGLOVE_CLIENT="$(cd "$(dirname "$0")/.." && pwd)/tests/foxglove-client"
if [ ! -f "$FOXGLOVE_CLIENT/node_modules/.installed-lock" ] \
   || [ "$FOXGLOVE_CLIENT/package-lock.json" -nt "$FOXGLOVE_CLIENT/node_modules/.installed-lock" ]; then
    echo "setup: installing the Foxglove WebSocket client (npm ci)" >&2
    (cd "$FOXGLOVE_CLIENT" && npm ci --no-audit --no-fund --loglevel=error >/dev/null)
    touch "$FOXGLOVE_CLIENT/node_modules/.installed-lock"
fi
if [ ! -f "$FOXGLOVE_CLIENT/python/.installed" ] \
   || [ "$FOXGLOVE_CLIENT/requirements.txt" -nt "$FOXGLOVE_CLIENT/python/.installed" ]; then
    echo "setup: installing the MCAP reader for Python (pip --target)" >&2
    rm -rf "$FOXGLOVE_CLIENT/python"
    python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
        --no-deps --target "$FOXGLOVE_CLIENT/python" -r "$FOXGLOVE_CLIENT/requirements.txt"
    touch "$FOXGLOVE_CLIENT/python/.installed"
fi
