#!/bin/sh
# canplayer (can-utils) replays a sim-bus candump log into vcan0 with its original
# timing, feeding the live daemon: every frame must arrive (candump sees the same input
# frames), every input wheel frame must be answered, and the answers must equal a replay
# of what was recorded.
#
# Under CPU load this once failed with "input frame 1205 differs": the recorder (a plain
# candump with the default ~200 KB receive buffer) fell behind and the kernel dropped
# frames from its queue, so the recording missed one. The recorder now has an 8 MiB buffer
# and reports its own drops (candump -d), and the daemon's summary its (rx_dropped=, from
# SO_RXQ_OVFL), so a loss is named where it happened instead of showing up as a mismatch.
set -eu
. "$(dirname "$0")/lib/common.sh"
e2e_setup canplayer

"$bin/sim-bus" run --scenario dry-asphalt --bus "log:$work/sim.log" --log-interface "$iface" \
    2> "$work/sim-bus.stderr"
start_dbc_recorder "$work/recorded.log"
start_daemon "$work/estimatord.stderr"
canplayer -I "$work/sim.log"
sleep 0.5
stop_daemon
stop_candump

no_recorder_drops "$work/recorded.log"
no_daemon_drops "$work/estimatord.stderr"
"$bin/e2e-check" same-inputs "$work/sim.log" "$work/recorded.log"
"$bin/e2e-check" outputs "$work/recorded.log"
replay_inputs "$work/recorded.log" "$work/replayed.log"
"$bin/e2e-check" live-vs-replay "$work/recorded.log" "$work/replayed.log"
