#!/usr/bin/env bash
# Simulated ABS stops through the RAV4's mapping (brake from the pedal switch alone) with a
# logger dropping about four bursts a second of up to 0.7 s: dry, wet, snow and ice, three
# seeds each. Prints report evaluate's line for each stop: the speed must never be far off
# while valid. Run from the repository's root; builds the release binaries first.
set -euo pipefail
cargo build --quiet --release -p sim-bus -p estimatord -p report
bin=target/release
config=examples/toyota-rav4-2017/estimatord.toml
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for road in dry-asphalt wet-asphalt snow ice; do
    for seed in 1 2 3; do
        scenario="$work/$road-$seed.toml"
        cat >"$scenario" <<SCENARIO
name = "lossy-$road-$seed"
description = "four wheels, $road, pedal switch, logger gaps"
initial_speed_mps = 30.0
seed = $seed
stop_speed_mps = 1.0
[controller]
brake_start_s = 5.0
target_slip = 0.15
[[wheel]]
name = "FL"
road = "$road"
[[wheel]]
name = "FR"
road = "$road"
[[wheel]]
name = "RL"
road = "$road"
[[wheel]]
name = "RR"
road = "$road"
[[fault]]
kind = "random-gaps"
start_s = 0.0
rate_hz = 4.0
max_duration_s = 0.7
SCENARIO
        "$bin/sim-bus" run --scenario "$scenario" --vehicle-config "$config" \
            --bus "log:$work/in.log" --truth "$work/truth.csv" 2>/dev/null
        "$bin/estimatord" replay --config "$config" --input "$work/in.log" \
            --output "$work/out.log" 2>/dev/null
        printf '%s seed %s: ' "$road" "$seed"
        "$bin/report" evaluate --truth "$work/truth.csv" --log "$work/out.log" | grep '^primary:'
    done
done
