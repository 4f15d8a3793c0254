#!/usr/bin/env bash
# Replay throughput (frames/s) and peak RSS of `estimatord replay` on a candump log of at least
# 1M frames, next to python-can + cantools decoding the same log.
#
#   daemon/bench/replay-throughput.sh [FRAMES_MIN]
#
# Prints, each the best of REPEAT runs (default 3; the machine is shared, so the fastest run is
# the one least disturbed): frames/s wall and per CPU-second and peak RSS of the default config
# (fuzzy) and of `comparison = true`, a batch of BATCH copies of the log replayed at once
# (default 2, one per core here), python-can + cantools on the same log, and the ratio of
# estimatord's wall rate to python's. The load average at the start is printed with them.
# OPENBLAS_NUM_THREADS=1, as the systemd unit sets it: replay uses no BLAS, but OpenBLAS's
# worker threads spin for about 0.1 s of CPU at start, on the cores the replay runs on.
# BENCH_LOG_ONLY=1 only generates the log (for profile.sh).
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
[ "${BENCH_LOG_ONLY:-0}" = 1 ] && exit 0
echo "load at start:$(uptime | sed 's/.*load average://')"
export OPENBLAS_NUM_THREADS=1
repeat=${REPEAT:-3}
batch=${BATCH:-2}

# Best of $repeat runs of `estimatord replay ARGS...` under GNU time: one result line, and
# the wall rate in $dir/rate-NAME for the ratio below. FRAMES is what the run reads in all.
measure() { # name, frames, args...
    local name=$1 total=$2 best="" i
    shift 2
    for ((i = 0; i < repeat; i++)); do
        RUST_LOG=warn /usr/bin/time -v -o "$dir/time.txt" target/release/estimatord replay "$@"
        local wall user sys rss
        wall=$(awk -F': ' '/Elapsed \(wall clock\)/ {print $2}' "$dir/time.txt")
        user=$(awk -F': ' '/User time/ {print $2}' "$dir/time.txt")
        sys=$(awk -F': ' '/System time/ {print $2}' "$dir/time.txt")
        rss=$(awk -F': ' '/Maximum resident set size/ {print $2}' "$dir/time.txt")
        best=$(python3 - "$wall" "$user" "$sys" "$rss" "$best" <<'PY'
import sys
wall, user, sys_t, rss, best = sys.argv[1:]
secs = sum(float(p) * 60 ** i for i, p in enumerate(reversed(wall.split(":"))))
run = (secs, float(user) + float(sys_t), int(rss))
if best:
    prev = tuple(float(x) for x in best.split())
    run = min(run, prev)
print(*run)
PY
)
    done
    python3 - "$name" "$total" "$best" "$dir/rate-${name//[^a-z]/_}" <<'PY'
import sys
name, frames, best, rate_file = sys.argv[1:]
secs, cpu, rss = (float(x) for x in best.split())
frames = int(frames)
open(rate_file, "w").write(f"{frames / secs}\n")
print(f"{name:>26}: {frames/secs:>12,.0f} frames/s wall ({frames/cpu:,.0f} per CPU-second), "
      f"{secs:.3f} s, peak RSS {rss/1024:.1f} MiB")
PY
}

measure "estimatord (fuzzy)" "$frames" \
    --config systemd/estimatord.toml --input "$log" --output "$dir/out-fuzzy.log"
sed -e 's/^# comparison = false/comparison = true/' \
    -e "s|^gains = \"gains.toml\"|gains = \"$PWD/systemd/gains.toml\"|" \
    systemd/estimatord.toml > "$dir/comparison.toml"
measure "estimatord (+comparison)" "$frames" \
    --config "$dir/comparison.toml" --input "$log" --output "$dir/out-comparison.log"
echo "frames out: $(wc -l < "$dir/out-fuzzy.log") (fuzzy), $(wc -l < "$dir/out-comparison.log") (+comparison)"

# A batch: $batch copies of the log (hard links, distinct names) replayed at once.
mkdir -p "$dir/batch-in"
batch_args=()
for ((i = 1; i <= batch; i++)); do
    ln -f "$log" "$dir/batch-in/copy-$i.log"
    batch_args+=(--input "$dir/batch-in/copy-$i.log")
done
measure "estimatord (batch of $batch)" "$((frames * batch))" \
    --config systemd/estimatord.toml "${batch_args[@]}" --output-dir "$dir/batch-out"
for ((i = 1; i <= batch; i++)); do
    cmp -s "$dir/batch-out/copy-$i.log" "$dir/out-fuzzy.log" \
        || { echo "batch output $i differs from the single replay" >&2; exit 1; }
done

# python-can reading the same log and cantools decoding every frame (no estimation at all).
python3 - "$log" "$dir/rate-python" <<'PY'
import sys, time, can, cantools
db = cantools.database.load_file("dbc/vehicle.dbc")
start = time.perf_counter()
n = 0
for msg in can.CanutilsLogReader(sys.argv[1]):
    db.decode_message(msg.arbitration_id, msg.data)
    n += 1
secs = time.perf_counter() - start
print(f"{'python-can + cantools':>26}: {n/secs:>12,.0f} frames/s wall, {secs:.3f} s (decode only)")
open(sys.argv[2], "w").write(f"{n / secs}\n")
PY
python3 - "$dir" <<'PY'
import sys
d = sys.argv[1]
rate = lambda name: float(open(f"{d}/rate-{name}").read())
py = rate("python")
print(f"ratio to python-can + cantools (wall): {rate('estimatord__fuzzy_') / py:.1f}x (fuzzy), "
      f"{rate('estimatord___comparison_') / py:.1f}x (+comparison)")
PY
