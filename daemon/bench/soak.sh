#!/usr/bin/env bash
# Soak: one simulated hour of 4 wheels at 100 Hz with a bus fault every few seconds
# (daemon/bench/soak.toml), piped from sim-bus straight into `estimatord replay` while the
# daemon's RSS is sampled from /proc/PID/status. Then checks that every frame is accounted for
# and that each reject counter matches the faults the scenario injected.
#
#   daemon/bench/soak.sh            # results in $SOAK_DIR (default target/soak)
#
# Exit status 1 if a counter does not match the injected faults or the RSS grew by more than
# 10 % from the first tenth of the run to its end. Not in CI: it takes a few seconds of wall
# time but builds the release binaries.
set -euo pipefail
cd "$(dirname "$0")/../.."
dir=${SOAK_DIR:-target/soak}
interval_s=${SOAK_RSS_INTERVAL_S:-0.05}
mkdir -p "$dir"
cargo build --quiet --release -p estimatord -p sim-bus

scenario=daemon/bench/soak.toml
log="$dir/soak-in.log"
out="$dir/soak-out.log"
err="$dir/estimatord.stderr"
rss="$dir/rss.txt"
: > "$rss"

start=$(date +%s.%N)
target/release/sim-bus run --scenario "$scenario" --bus log:- | tee "$log" |
    RUST_LOG=info target/release/estimatord replay --config systemd/estimatord.toml \
        --input - --output "$out" 2> "$err" &
pid=$!
while kill -0 "$pid" 2>/dev/null; do
    awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null >> "$rss" || true
    sleep "$interval_s"
done
wait "$pid"
end=$(date +%s.%N)

summary=$(grep -E 'INFO.* frames in=' "$err" | tail -1)
[ -n "$summary" ] || { echo "soak: no final summary line in $err" >&2; exit 1; }

python3 "$(dirname "$0")/soak_check.py" "$scenario" "$log" "$out" "$rss" "$summary" "$start" "$end"
