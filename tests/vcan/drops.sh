#!/bin/sh
# The kernel's drops reach the daemon's counters (SO_RXQ_OVFL, as candump -d reads them).
# The daemon is stopped (SIGSTOP) while cangen writes far more frames with an input id than
# its socket's receive queue holds, so the kernel drops the rest. Once it runs again, a few
# more frames bring the kernel's drop count along (a drop is only reported with a frame
# received after it), and the summary must account for every frame sent: frames in (what it
# read) plus rx_dropped (what the kernel dropped) equals what cangen sent, with a warning.
set -eu
. "$(dirname "$0")/lib/common.sh"
e2e_setup drops

burst=5000
after=20
start_daemon "$work/estimatord.stderr"
kill -STOP "$daemon_pid"
# 0x1A0 passes the daemon's kernel filter (its payloads fail the checksum: rejected, counted).
cangen "$iface" -I 1A0 -L 8 -D i -g 0 -n "$burst"
kill -CONT "$daemon_pid"
sleep 0.5
cangen "$iface" -I 1A0 -L 8 -D i -g 5 -n "$after"
sleep 0.5
stop_daemon

summary=$(grep "frames in=" "$work/estimatord.stderr" | tail -n 1)
echo "$0: $summary"
frames_in=$(printf '%s\n' "$summary" | sed -n 's/.*frames in=\([0-9]*\) .*/\1/p')
dropped=$(printf '%s\n' "$summary" | sed -n 's/.* rx_dropped=\([0-9]*\) .*/\1/p')
[ -n "$frames_in" ] && [ -n "$dropped" ] || { echo "$0: no counts in the summary" >&2; exit 1; }
sent=$((burst + after))
echo "$0: sent $sent, read $frames_in, dropped by the kernel $dropped"
[ "$dropped" -gt 0 ] || { echo "$0: the kernel's drops were not counted (rx_dropped=0)" >&2; exit 1; }
[ $((frames_in + dropped)) -eq "$sent" ] || {
    echo "$0: frames in ($frames_in) + rx_dropped ($dropped) != $sent frames sent" >&2
    exit 1
}
grep -q "the kernel dropped" "$work/estimatord.stderr" || {
    echo "$0: no warning about the drops" >&2
    exit 1
}
echo "$0: every frame accounted for: $frames_in read, $dropped dropped by the kernel"
