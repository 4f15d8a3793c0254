#!/usr/bin/env bash
# Where `estimatord replay` spends its time: perf samples with DWARF call stacks over the log
# of replay-throughput.sh, a flamegraph, and the share of the samples per stage (candump
# parse, pipeline parts, output format, I/O, tracing, glue; see profile_breakdown.py).
#
#   daemon/bench/profile.sh [CONFIG]          # default systemd/estimatord.toml
#
# Needs perf (Debian: linux-perf) and inferno (`cargo install inferno`). Writes
# $BENCH_DIR/$PROFILE_NAME.{perf.data,folded,svg} (BENCH_DIR default target/bench-replay,
# PROFILE_NAME default profile). BIN profiles another build of estimatord (a "before").
set -euo pipefail
cd "$(dirname "$0")/../.."
dir=${BENCH_DIR:-target/bench-replay}
name=${PROFILE_NAME:-profile}
config=${1:-systemd/estimatord.toml}
bin=${BIN:-target/release/estimatord}
# Builds the release binaries and the log, if need be.
BENCH_LOG_ONLY=1 daemon/bench/replay-throughput.sh
log="$dir/soak-1000000.log"
echo "load at start:$(uptime | sed 's/.*load average://')"
# As the unit runs it (and replay-throughput.sh measures it): no idle OpenBLAS threads.
OPENBLAS_NUM_THREADS=1 RUST_LOG=warn perf record -F 4000 -g --call-graph dwarf,16384 \
    -o "$dir/$name.perf.data" -- \
    "$bin" replay --config "$config" --input "$log" --output "$dir/$name.out.log"
perf script -i "$dir/$name.perf.data" 2>/dev/null | inferno-collapse-perf --all > "$dir/$name.folded"
# --minwidth drops frames under 0.5 % of the samples: the SVG stays small enough to commit.
inferno-flamegraph --title "estimatord replay $(basename "$config"), $(wc -l < "$log") frames" \
    --minwidth 0.5 < "$dir/$name.folded" > "$dir/$name.svg"
echo "flamegraph: $dir/$name.svg ($(du -h "$dir/$name.svg" | cut -f1))"
python3 daemon/bench/profile_breakdown.py "$dir/$name.folded" "$(wc -l < "$log")"
