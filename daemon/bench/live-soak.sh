#!/bin/sh
# Live soak on a real SocketCAN vcan0: daemon/bench/soak.toml (4 wheels at 100 Hz, a bus fault
# every few seconds) from sim-bus in real time into `estimatord run`, recorded by candump -L as
# an independent client, while the daemon's VmRSS is sampled every second. Then the same
# fault-count checks as the replay soak (daemon/bench/soak_check.py), on what the recorder saw.
#
#   cargo build --release -p sim-bus -p estimatord -p e2e-tests
#   cargo xtask vcan-run --timeout 4000 -- daemon/bench/live-soak.sh   # LIVE_SOAK_S=3600
#
# Exit status 1 on any mismatch, on a recorder drop, or on RSS growth over 10 %.
set -eu
cd "$(dirname "$0")/../.."
E2E_CONFIG=${E2E_CONFIG:-systemd/estimatord.toml}
. tests/vcan/lib/common.sh
e2e_setup live-soak
secs=${LIVE_SOAK_S:-3600}
sed "s/^max_duration_s = .*/max_duration_s = $secs/" daemon/bench/soak.toml > "$work/soak.toml"

start_dbc_recorder "$work/raw.log"
RUST_LOG=info start_daemon "$work/estimatord.stderr"
: > "$work/rss.txt"
( while kill -0 "$daemon_pid" 2>/dev/null; do
      awk '/^VmRSS:/ { print $2 }' "/proc/$daemon_pid/status" >> "$work/rss.txt" 2>/dev/null || true
      sleep 1
  done ) &
pids="$pids $!"
start=$(date +%s.%N)
"$bin/sim-bus" run --scenario "$work/soak.toml" --bus "can:$iface" 2> "$work/sim-bus.stderr"
end=$(date +%s.%N)
sleep 0.5
stop_daemon
stop_candump

no_recorder_drops "$work/raw.log"
# Split by id: the recorder only took vehicle.dbc's ids, and 0x1A0-0x1C0 are the inputs.
awk -v in_log="$work/in.log" -v out_log="$work/out.log" '{
    if ($3 ~ /^(1A0|1A1|1B0|1B1|1C0)#/) print > in_log; else print > out_log
}' "$work/raw.log"
summary=$(grep -E 'INFO.* frames in=' "$work/estimatord.stderr" | tail -n 1)
[ -n "$summary" ] || { echo "$0: no final summary line" >&2; exit 1; }
SOAK_END_TIMEOUTS=4 python3 daemon/bench/soak_check.py "$work/soak.toml" "$work/in.log" \
    "$work/out.log" "$work/rss.txt" "$summary" "$start" "$end"
