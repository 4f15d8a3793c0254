#!/bin/sh
# Live bench on a real SocketCAN vcan0: 4 wheels at 100 Hz from sim-bus into `estimatord run`,
# recorded by candump -L as an independent client, in three phases:
#
#   quiet     nothing else on the bus
#   busload   foreign ids at a saturated 1 Mbit/s bus (bursts of 9 frames every 1 ms)
#   flood     foreign ids as fast as cangen can write them (-g 0), far beyond any real bus
#
# Each phase prints the wheel-frame-to-estimate latency (p50/p90/p99/max, from candump's kernel
# receive timestamps), the estimates per second, the daemon's CPU share (utime + stime from
# /proc/PID/stat over the phase) and peak RSS (VmHWM), and the foreign frames per second
# actually sent (tx_packets of vcan0). Every input wheel frame must be answered and every
# output counter continuous, or it exits 1. A measurement, not a test: no timing bound.
#
#   cargo build --release -p sim-bus -p estimatord -p e2e-tests
#   cargo xtask vcan-run -- daemon/bench/live.sh        # LIVE_S=40 by default
#
# In the qemu VM (TCG, 1 vCPU) the figures are VM figures: emulation inflates CPU time and
# latency many times over a native gateway.
set -eu
cd "$(dirname "$0")/../.."
E2E_CONFIG=${E2E_CONFIG:-systemd/estimatord.toml}
. tests/vcan/lib/common.sh
e2e_setup live-bench
live_s=${LIVE_S:-40}
phases=${LIVE_PHASES:-quiet busload flood}
tck=$(getconf CLK_TCK)

sed "s/^max_duration_s = .*/max_duration_s = $live_s/" daemon/bench/live.toml > "$work/live.toml"

cpu_ticks() { # utime + stime of PID (fields 14 and 15; the name in field 2 has no spaces)
    awk '{ print $14 + $15 }' "/proc/$1/stat"
}
tx_packets() { cat "/sys/class/net/$iface/statistics/tx_packets"; }

start_flood() {
    case $1 in
        quiet) flood_pids= ;;
        # 9 standard + 9 extended frames per ms at most: a 1 Mbit/s bus carries about 9,000.
        busload)
            cangen "$iface" -g 1 -c 5 -I 555 -L 8 -D r -p 10 &
            flood_pids=$!
            cangen "$iface" -g 1 -c 4 -e -I 18FEF100 -L 8 -D r -p 10 &
            flood_pids="$flood_pids $!" ;;
        flood)
            cangen "$iface" -g 0 -I 555 -L 8 -D r -p 10 &
            flood_pids=$!
            cangen "$iface" -g 0 -e -I 18FEF100 -L 8 -D r -p 10 &
            flood_pids="$flood_pids $!" ;;
        *) echo "$0: unknown phase $1" >&2; exit 1 ;;
    esac
    pids="$pids $flood_pids"
}
stop_flood() {
    for p in $flood_pids; do kill "$p"; wait "$p" 2>/dev/null || true; done
}

for phase in $phases; do
    echo "== $phase: $live_s s of 4 wheels at 100 Hz"
    start_dbc_recorder "$work/$phase.log"
    start_daemon "$work/$phase.estimatord.stderr"
    start_flood "$phase"
    tx0=$(tx_packets)
    cpu0=$(cpu_ticks "$daemon_pid")
    t0=$(date +%s.%N)
    "$bin/sim-bus" run --scenario "$work/live.toml" --bus "can:$iface" 2> "$work/$phase.sim-bus.stderr"
    t1=$(date +%s.%N)
    cpu1=$(cpu_ticks "$daemon_pid")
    tx1=$(tx_packets)
    hwm=$(awk '/^VmHWM:/ { print $2 }' "/proc/$daemon_pid/status")
    stop_flood
    sleep 0.3
    stop_daemon
    stop_candump
    no_recorder_drops "$work/$phase.log"
    own=$(wc -l < "$work/$phase.log")
    awk -v c0="$cpu0" -v c1="$cpu1" -v t0="$t0" -v t1="$t1" -v tck="$tck" -v tx0="$tx0" \
        -v tx1="$tx1" -v own="$own" -v hwm="$hwm" 'BEGIN {
        wall = t1 - t0
        printf "%s: wall %.1f s; daemon CPU %.2f s = %.2f %% of a core; peak RSS %d kB; foreign frames %.0f/s\n",
            "'"$phase"'", wall, (c1 - c0) / tck, 100 * (c1 - c0) / tck / wall, hwm, (tx1 - tx0 - own) / wall
    }'
    "$bin/e2e-check" latency "$work/$phase.log"
    "$bin/e2e-check" outputs "$work/$phase.log"
    grep "frames in=" "$work/$phase.estimatord.stderr" | tail -n 1
done
