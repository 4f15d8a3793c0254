#!/usr/bin/env bash
# Replay throughput (frames/s) and peak RSS of `estimatord replay` on a candump log of at least
# 1M frames, next to python-can + cantools decoding the same log.
#
#   daemon/bench/replay-throughput.sh [FRAMES_MIN]
#
# The log is a 4-wheel, 100 Hz sim-bus run (5 input frames per 10 ms cycle): an ABS stop from
# 30 m/s repeated by the simulator's cruise-then-brake scenario below, long enough for
# FRAMES_MIN (default 1,000,000) frames. It is generated once into $BENCH_DIR (default
# target/bench-replay) and reused. Requires /usr/bin/time (GNU time), python3 with python-can
# and cantools for the comparison.
set -euo pipefail
cd "$(dirname "$0")/../.."
frames_min=${1:-1000000}
dir=${BENCH_DIR:-target/bench-replay}
mkdir -p "$dir"

cargo build --quiet --release -p estimatord -p sim-bus

# 4 wheels cruising at 30 m/s, so the run is as long as we need (5 frames per 10 ms).
duration_s=$(( (frames_min / 5 + 99) / 100 + 1 ))
cat > "$dir/soak.toml" <<TOML
name = "bench-soak"
description = "4 wheels, dry asphalt, 30 m/s cruise for ${duration_s} s, then an ABS stop"
initial_speed_mps = 30.0
seed = 7
stop_speed_mps = 1.0
max_duration_s = $(( duration_s + 10 ))

[controller]
kind = "abs"
brake_start_s = ${duration_s}.0

[[wheel]]
name = "FL"
road = "dry-asphalt"

[[wheel]]
name = "FR"
road = "dry-asphalt"

[[wheel]]
name = "RL"
road = "dry-asphalt"

[[wheel]]
name = "RR"
road = "dry-asphalt"
TOML
log="$dir/soak-${frames_min}.log"
if [ ! -s "$log" ]; then
    target/release/sim-bus run --scenario "$dir/soak.toml" --bus "log:$log" >/dev/null
fi
frames=$(wc -l < "$log")
echo "log: $log, $frames frames, $(du -h "$log" | cut -f1)"

measure() { # name, config
    local name=$1 config=$2
    RUST_LOG=warn /usr/bin/time -v -o "$dir/time-$name.txt" \
        target/release/estimatord replay --config "$config" --input "$log" --output "$dir/out-$name.log"
    local wall rss user sys out
    wall=$(awk -F': ' '/Elapsed \(wall clock\)/ {print $2}' "$dir/time-$name.txt")
    user=$(awk -F': ' '/User time/ {print $2}' "$dir/time-$name.txt")
    sys=$(awk -F': ' '/System time/ {print $2}' "$dir/time-$name.txt")
    rss=$(awk -F': ' '/Maximum resident set size/ {print $2}' "$dir/time-$name.txt")
    out=$(wc -l < "$dir/out-$name.log")
    python3 - "$name" "$frames" "$out" "$wall" "$user" "$sys" "$rss" <<'PY'
import sys
name, frames, out, wall, user, sys_t, rss = sys.argv[1:]
parts = [float(p) for p in wall.split(":")]
secs = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
cpu = float(user) + float(sys_t)
print(f"{name:>22}: {int(frames)/secs:>12,.0f} frames/s wall ({int(frames)/cpu:,.0f} per CPU-second), "
      f"{secs:.3f} s, {int(out):,} frames out, peak RSS {int(rss)/1024:.1f} MiB")
PY
}

measure "estimatord (fuzzy)" systemd/estimatord.toml
sed -e 's/^# comparison = false/comparison = true/' \
    -e "s|^gains = \"gains.toml\"|gains = \"$PWD/systemd/gains.toml\"|" \
    systemd/estimatord.toml > "$dir/comparison.toml"
measure "estimatord (+comparison)" "$dir/comparison.toml"

# python-can reading the same log and cantools decoding every frame (no estimation at all).
python3 - "$log" <<'PY'
import sys, time, can, cantools
db = cantools.database.load_file("dbc/vehicle.dbc")
start = time.perf_counter()
n = 0
for msg in can.CanutilsLogReader(sys.argv[1]):
    db.decode_message(msg.arbitration_id, msg.data)
    n += 1
secs = time.perf_counter() - start
print(f"{'python-can + cantools':>22}: {n/secs:>12,.0f} frames/s wall, {secs:.3f} s (decode only)")
PY
