#!/bin/sh
# 100 % bus load of foreign ids while the daemon runs: two cangen processes write standard
# and extended frames with ids outside vehicle.dbc as fast as vcan0 takes them (far beyond the
# ~9,000 frames/s of a saturated 1 Mbit/s bus) during a live four-wheel stop. The daemon's
# kernel filters keep them off its socket. Every input frame must still reach it, every input
# wheel frame must be answered, the output counters must stay continuous, the estimates must
# equal a replay of the recorded inputs, and the flood must really have exceeded 9,000 frames/s.
set -eu
. "$(dirname "$0")/lib/common.sh"
e2e_setup flood

"$bin/sim-bus" run --scenario four-wheel --bus "log:$work/sim.log" --log-interface "$iface" \
    2> "$work/sim-bus-log.stderr"
start_dbc_recorder "$work/raw.log"
start_daemon "$work/estimatord.stderr"
tx0=$(cat "/sys/class/net/$iface/statistics/tx_packets")
t0=$(date +%s.%N)
cangen "$iface" -g 0 -I 555 -L 8 -D r -p 10 &
pids="$pids $!"
cangen "$iface" -g 0 -e -I 18FEF100 -L 8 -D r -p 10 &
pids="$pids $!"
"$bin/sim-bus" run --scenario four-wheel --bus "can:$iface" 2> "$work/sim-bus.stderr"
tx1=$(cat "/sys/class/net/$iface/statistics/tx_packets")
t1=$(date +%s.%N)
for p in $pids; do
    [ "$p" = "$daemon_pid" ] || [ "$p" = "$dump_pid" ] || kill "$p"
done
sleep 0.3
stop_daemon
stop_candump

no_recorder_drops "$work/raw.log"
no_daemon_drops "$work/estimatord.stderr"
cp "$work/raw.log" "$work/recorded.log"
own=$(wc -l < "$work/recorded.log")
rate=$(awk -v a="$tx0" -v b="$tx1" -v own="$own" -v t0="$t0" -v t1="$t1" \
    'BEGIN { printf "%.0f", (b - a - own) / (t1 - t0) }')
echo "$0: foreign frames on $iface: $rate/s"
[ "$rate" -ge 9000 ] || { echo "$0: the flood reached only $rate frames/s, not the 9,000 of a full 1 Mbit/s bus" >&2; exit 1; }

"$bin/e2e-check" same-inputs "$work/sim.log" "$work/recorded.log"
"$bin/e2e-check" latency "$work/recorded.log"
"$bin/e2e-check" outputs "$work/recorded.log"
replay_inputs "$work/recorded.log" "$work/replayed.log"
"$bin/e2e-check" live-vs-replay "$work/recorded.log" "$work/replayed.log"
summary=$(grep "frames in=" "$work/estimatord.stderr" | tail -n 1)
echo "$0: $summary"
inputs=$("$bin/e2e-check" inputs "$work/recorded.log" | wc -l)
case "$summary" in
    *"frames in=$inputs "*) ;;
    *) echo "$0: the daemon did not count exactly the $inputs input frames on the bus" >&2; exit 1 ;;
esac
case "$summary" in
    *" rx_failures=0 "*) ;;
    *) echo "$0: receive failures under the flood" >&2; exit 1 ;;
esac
