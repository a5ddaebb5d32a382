#!/usr/bin/env bash
# Throughput and 1 kHz latency across two hosts, beside the one-host figures of `dualarm bench`.
# As root: two network namespaces joined by a veth pair (loopback multicast off inside them, so
# every message between the sides crosses the veth, as between two computers), the arm side
# (sim-arm, kinematics) in `robot`, the planner and joint resolution in `station`:
#   launch/bench/two-host-lockstep.ron  lockstep thesis-sim, 20 s: sim-arm ticks/s
#   launch/bench/two-host-realtime.ron  exp1 at 1 kHz in real time, 20 s: sim-arm's round trip
#                                       (status published -> each arm's command received)
# Usage: scripts/bench-two-hosts.sh [RUNS (3)] [--no-one-host]
# Prints each run and the medians; then `dualarm bench --runs RUNS --transport one-url` (the same
# two figures on one host, beside the relay graph) unless --no-one-host.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-3}
[[ "$runs" =~ ^[1-9][0-9]*$ ]] || { echo "error: RUNS must be a positive integer, not \`$runs\`" >&2; exit 2; }
[ "$(id -u)" -eq 0 ] || { echo "error: needs root (network namespaces)" >&2; exit 2; }
bin=target/release
[ -x "$bin/dualarm" ] || { echo "error: build first: cargo build --release --workspace --bins" >&2; exit 2; }
ns="dabench$$"
work=$(mktemp -d)
cleanup() { ip netns del "$ns-robot" 2>/dev/null || true; ip netns del "$ns-station" 2>/dev/null || true; rm -rf "$work"; }
trap cleanup EXIT
ip netns add "$ns-robot"; ip netns add "$ns-station"
ip -n "$ns-robot" link add veth0 type veth peer name veth0 netns "$ns-station"
ip -n "$ns-robot" addr add 10.200.0.1/30 dev veth0
ip -n "$ns-station" addr add 10.200.0.2/30 dev veth0
for h in robot station; do
    ip -n "$ns-$h" link set veth0 up
    ip -n "$ns-$h" link set lo up
    ip -n "$ns-$h" link set lo multicast off
    ip -n "$ns-$h" route add 224.0.0.0/4 dev veth0
done

# One run of launch/bench/$1.ron across the namespaces; prints sim-arm's last MODULE_STATUS
# counters as `name=value` pairs (seq, uptime, rt_*).
one_run() {
    local file="launch/bench/$1.ron" dir="$work/$1-$2"
    mkdir -p "$dir"
    ip netns exec "$ns-robot" "$bin/dualarm" launch "$file" --host robot --quiet \
        --log-dir "$dir" --record "$dir/run.lcmlog" >"$dir/robot.out" 2>&1 &
    local robot=$!
    sleep 1.5
    ip netns exec "$ns-station" "$bin/dualarm" launch "$file" --host station --quiet \
        --log-dir "$dir" >"$dir/station.out" 2>&1 || true
    wait "$robot" || true
    "$bin/dualarm" export "$dir/run.lcmlog" --csv "$dir/csv" --channels '^MODULE_STATUS$' >/dev/null
    python3 - "$dir/csv/MODULE_STATUS.csv" <<'PY'
import csv, sys
rows = [r for r in csv.DictReader(open(sys.argv[1])) if r["name"] == "sim-arm" and r.get("counter_seq")]
running = [r for r in rows if r["state"] in ("1", "Running")] or rows
a, b = running[0], running[-1]
out = {"ticks_per_s": (float(b["counter_seq"]) - float(a["counter_seq"])) / max(1e-9, float(b["uptime"]) - float(a["uptime"]))}
for k in ("rt_samples", "rt_p50_us", "rt_p99_us", "rt_max_us", "rt_lost"):
    if b.get("counter_" + k):
        out[k] = b["counter_" + k]
print(" ".join(f"{k}={v:.0f}" if isinstance(v, float) else f"{k}={v}" for k, v in out.items()))
PY
}

median() { sort -n | awk '{v[NR]=$1} END {print (NR%2 ? v[(NR+1)/2] : (v[NR/2]+v[NR/2+1])/2)}'; }

echo "two hosts (veth between network namespaces), $runs runs each:"
: >"$work/lock"; : >"$work/rt"
for i in $(seq "$runs"); do
    l=$(one_run two-host-lockstep "$i"); echo "  lockstep run $i: $l"; echo "$l" >>"$work/lock"
    r=$(one_run two-host-realtime "$i"); echo "  1 kHz run $i:    $r"; echo "$r" >>"$work/rt"
done
field() { tr ' ' '\n' <"$1" | sed -n "s/^$2=//p" | median; }
echo "two hosts, medians: lockstep $(field "$work/lock" ticks_per_s) ticks/s;" \
     "1 kHz round trip p50 $(field "$work/rt" rt_p50_us) us, p99 $(field "$work/rt" rt_p99_us) us," \
     "max $(field "$work/rt" rt_max_us) us, lost $(field "$work/rt" rt_lost)"
if [ "${2:-}" != "--no-one-host" ]; then
    echo "one host (dualarm bench --runs $runs --transport one-url --latency-seconds 20):"
    "$bin/dualarm" bench --runs "$runs" --transport one-url --latency-seconds 20
fi
