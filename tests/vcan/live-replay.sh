#!/bin/sh
# The paper's scenario 1 live on vcan0: sim-bus and estimatord as separate processes on
# the real SocketCAN bus, candump -L recording both sides as an independent client. The
# recorded inputs, replayed with `estimatord replay`, must give the estimates the live
# daemon sent (same frames, same kernel timestamps, same deterministic pipeline).
set -eu
. "$(dirname "$0")/lib/common.sh"
e2e_setup live-replay

# The recorder with a big buffer, reporting its own drops: a plain candump falls behind
# under CPU load and loses frames, which then looked like unanswered wheel frames.
start_dbc_recorder "$work/recorded.log"
start_daemon "$work/estimatord.stderr"
# Real time on can: (3 s of braking after the scenario's cruise).
"$bin/sim-bus" run --scenario dry-asphalt --bus "can:$iface" --truth "$work/truth.csv" \
    2> "$work/sim-bus.stderr"
sleep 0.5
stop_daemon
stop_candump

no_recorder_drops "$work/recorded.log"
no_daemon_drops "$work/estimatord.stderr"
"$bin/e2e-check" outputs "$work/recorded.log"
replay_inputs "$work/recorded.log" "$work/replayed.log"
"$bin/e2e-check" live-vs-replay "$work/recorded.log" "$work/replayed.log"
