#!/usr/bin/env bash
# Installs what dualarm needs on a Debian/Ubuntu machine and enables loopback multicast.
# Idempotent and quiet when everything is already there. Needs root (or sudo) only for
# what is missing.
set -euo pipefail

PACKAGES=(liblcm-dev liblcm-bin liblcm-java libglib2.0-dev libclang-dev pkg-config
          default-jdk-headless python3 fontconfig fonts-dejavu-core iproute2 procps)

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

if ! cargo nextest --version >/dev/null 2>&1; then
    echo "setup: installing cargo-nextest" >&2
    cargo install --locked cargo-nextest >/dev/null
fi
