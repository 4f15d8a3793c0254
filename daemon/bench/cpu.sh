#!/usr/bin/env bash
# CPU share of the daemon at 4 wheels x 100 Hz on this host, without vcan: sim-bus paces
# daemon/bench/live.toml in real time (--realtime) into `estimatord replay` through a pipe, so
# the daemon does the work of a live run (a read per frame, decode, estimate, encode, write)
# with pipe syscalls in place of socket ones. GNU time gives its user + system CPU.
#
#   daemon/bench/cpu.sh        # LIVE_S=40 simulated (and wall) seconds by default
#   LIVE_NO_BUILD=1 cargo xtask vcan-run -- daemon/bench/cpu.sh   # the same inside the VM, to
#                              # compare the VM's CPU time with the host's for the same work
set -euo pipefail
# As the systemd unit sets it: OpenBLAS (linked for `estimatord design`) otherwise starts a
# worker per core that spins for ~0.1 s of CPU at start.
export OPENBLAS_NUM_THREADS=1
cd "$(dirname "$0")/../.."
dir=${LIVE_CPU_DIR:-target/cpu-bench}
secs=${LIVE_S:-40}
mkdir -p "$dir"
# LIVE_NO_BUILD=1: use the binaries as they are (in the vcan VM, where building is slow).
[ "${LIVE_NO_BUILD:-0}" = 1 ] || cargo build --quiet --release -p estimatord -p sim-bus
sed "s/^max_duration_s = .*/max_duration_s = $secs/" daemon/bench/live.toml > "$dir/live.toml"

start=$(date +%s.%N)
target/release/sim-bus run --realtime --scenario "$dir/live.toml" --bus log:- |
    /usr/bin/time -f "%U %S %M" -o "$dir/time.txt" target/release/estimatord replay \
        --config systemd/estimatord.toml --input - --output "$dir/out.log" 2> "$dir/estimatord.stderr"
end=$(date +%s.%N)
read -r user sys maxrss_kb < "$dir/time.txt"
frames_in=$(grep -oE 'frames in=[0-9]+' "$dir/estimatord.stderr" | tail -n 1 | cut -d= -f2)
awk -v u="$user" -v s="$sys" -v a="$start" -v b="$end" -v n="$frames_in" -v rss="$maxrss_kb" 'BEGIN {
    wall = b - a
    printf "wall %.1f s, %d frames in; estimatord CPU user %.2f s + sys %.2f s = %.3f %% of a core; peak RSS %d kB\n",
        wall, n, u, s, 100 * (u + s) / wall, rss
}'
