#!/bin/sh
# canplayer (can-utils) replays a sim-bus candump log into vcan0 with its original
# timing, feeding the live daemon: every frame must arrive (candump sees the same input
# frames), every input wheel frame must be answered, and the answers must equal a replay
# of what was recorded.
set -eu
. "$(dirname "$0")/lib/common.sh"
e2e_setup canplayer

"$bin/sim-bus" run --scenario dry-asphalt --bus "log:$work/sim.log" --log-interface "$iface" \
    2> "$work/sim-bus.stderr"
start_candump "$work/recorded.log"
start_daemon "$work/estimatord.stderr"
canplayer -I "$work/sim.log"
sleep 0.5
stop_daemon
stop_candump

"$bin/e2e-check" same-inputs "$work/sim.log" "$work/recorded.log"
"$bin/e2e-check" outputs "$work/recorded.log"
replay_inputs "$work/recorded.log" "$work/replayed.log"
"$bin/e2e-check" live-vs-replay "$work/recorded.log" "$work/replayed.log"
