#!/bin/sh
# cansend injects malformed frames into the live daemon: a wheel speed frame with the
# wrong DLC and one with a bad checksum. The daemon must keep running, count both (the
# RejectedFrames signal of its EstimatorStatus, seen by candump, and its summary log
# line), still answer a good frame afterwards, and exit 0 on SIGTERM.
set -eu
. "$(dirname "$0")/lib/common.sh"
e2e_setup malformed

# A well-formed WheelSpeedsFront frame (good checksum and counter) from sim-bus.
"$bin/sim-bus" run --scenario dry-asphalt --bus "log:$work/sim.log" --log-interface "$iface" \
    2> "$work/sim-bus.stderr"
good=$(awk '$3 ~ /^1A0#/ { print $3; exit }' "$work/sim.log")
data=${good#1A0#}
[ ${#data} -eq 16 ] || { echo "$0: no 8-byte 1A0 frame in the sim-bus log" >&2; exit 1; }
# The checksum is the last byte (vehicle.dbc: WSF_Checksum at bit 56); flip bits in it.
head=$(printf '%s' "$data" | cut -c1-14)
sum=$(printf '%s' "$data" | cut -c15-16)
bad_sum=$(printf '%02X' $((0x$sum ^ 0xA5)))

start_candump "$work/recorded.log"
start_daemon "$work/estimatord.stderr"
cansend "$iface" "1A0#0102"               # DLC 2, the DBC says 8
cansend "$iface" "1A0#$head$bad_sum"      # checksum wrong
sleep 0.3
kill -0 "$daemon_pid" || { echo "$0: estimatord died on malformed frames" >&2; exit 1; }
cansend "$iface" "$good"                  # still answered
sleep 0.5
stop_daemon
stop_candump

cat "$work/recorded.log"
"$bin/e2e-check" rejected "$work/recorded.log" 2
"$bin/e2e-check" outputs "$work/recorded.log"
# The final counters summary names both reasons.
summary=$(grep "frames in=" "$work/estimatord.stderr" | tail -n 1)
echo "$0: $summary"
case "$summary" in
    *"dlc=1 "*) ;;
    *) echo "$0: the summary does not count the bad DLC" >&2; exit 1 ;;
esac
case "$summary" in
    *"checksum=1 "*) ;;
    *) echo "$0: the summary does not count the bad checksum" >&2; exit 1 ;;
esac
grep -q "rejected input frame" "$work/estimatord.stderr" || {
    echo "$0: no rejection logged" >&2
    exit 1
}
echo "$0: both malformed frames rejected and counted; the daemon kept running"
