#!/bin/sh
# Smoke test of real SocketCAN on vcan0: candump, as an independent client,
# must record exactly the two frames that cansend puts on the bus, in order.
# Run it with `cargo xtask vcan-test` (natively or in the qemu VM).
set -eu

iface=${VCAN_IFACE:-vcan0}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
log="$work/candump.log"

# -n 2: exit after two frames; the timeout turns a lost frame into a failure, not a hang.
timeout 30 candump -L -n 2 "$iface" > "$log" &
dump=$!

# Send only once candump's raw socket is bound: it then shows in the CAN receive
# lists as a `raw` receiver on $iface (columns: device can_id mask ... ident).
bound() {
    cat /proc/net/can/rcvlist_* 2>/dev/null | awk -v dev="$iface" '$1 == dev && $NF == "raw" { found = 1 } END { exit !found }'
}
tries=0
until bound; do
    tries=$((tries + 1))
    if [ "$tries" -gt 100 ]; then
        echo "smoke: candump never bound to $iface" >&2
        exit 1
    fi
    sleep 0.1
done

cansend "$iface" 123#DEADBEEF
cansend "$iface" 1A0#0102030405060708

if ! wait "$dump"; then
    echo "smoke: candump did not receive two frames (log follows)" >&2
    cat "$log" >&2
    exit 1
fi

expected="$iface 123#DEADBEEF
$iface 1A0#0102030405060708"
# candump -L lines are `(seconds.micros) iface id#data`; check the stamp's form, then drop it.
if grep -vqE '^\([0-9]+\.[0-9]{6}\) ' "$log"; then
    echo "smoke: malformed candump -L line:" >&2
    cat "$log" >&2
    exit 1
fi
got=$(cut -d' ' -f2- "$log")
if [ "$got" != "$expected" ]; then
    echo "smoke: candump recorded something else" >&2
    echo "expected:" >&2; echo "$expected" >&2
    echo "got:" >&2; echo "$got" >&2
    exit 1
fi
echo "smoke: candump recorded both frames on $iface"
