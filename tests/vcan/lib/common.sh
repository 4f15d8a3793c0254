# Shared helpers of the tests/vcan/*.sh end-to-end scripts (sourced, not run).
# They use the release binaries that `cargo xtask vcan-test` builds before it boots
# the VM, and keep their artefacts under target/vcan-e2e/NAME for a look on failure.

iface=${VCAN_IFACE:-vcan0}
target=${XTASK_TARGET_DIR:-target}
bin=$target/release
config=${E2E_CONFIG:-report/eval.toml}
export OPENBLAS_NUM_THREADS=1

for b in sim-bus estimatord e2e-check; do
    if [ ! -x "$bin/$b" ]; then
        echo "$0: $bin/$b is missing: build it with cargo build --release -p sim-bus -p estimatord -p e2e-tests" >&2
        exit 1
    fi
done

# e2e_setup NAME: a fresh artefact folder in $work.
e2e_setup() {
    work=$target/vcan-e2e/$1
    rm -rf "$work"
    mkdir -p "$work"
    pids=
    trap e2e_cleanup EXIT
}

# Kill whatever this script started and is still running (by pid, never by name), and
# keep the script's exit status.
e2e_cleanup() {
    status=$?
    for p in $pids; do
        kill "$p" 2>/dev/null || true
    done
    exit "$status"
}

# The number of raw CAN receivers (sockets with their filters) bound on $iface.
raw_receivers() {
    cat /proc/net/can/rcvlist_* 2>/dev/null | awk -v dev="$iface" '$1 == dev && $NF == "raw" { n++ } END { print n + 0 }'
}

receivers_above() {
    [ "$(raw_receivers)" -gt "$1" ]
}

# wait_for DESCRIPTION COMMAND...: poll COMMAND every 0.1 s, at most 30 s.
wait_for() {
    what=$1
    shift
    tries=0
    until "$@"; do
        tries=$((tries + 1))
        if [ "$tries" -gt 300 ]; then
            echo "$0: timed out waiting for $what" >&2
            exit 1
        fi
        sleep 0.1
    done
}

# start_candump FILE [ARGS...]: candump -L ARGS (default $iface; e.g. "-r 8388608 vcan0,1A0:7FF"
# for a bigger buffer and only some ids) > FILE in the background, once it is bound.
start_candump() {
    before=$(raw_receivers)
    out=$1
    shift
    [ $# -gt 0 ] || set -- "$iface"
    candump -L "$@" > "$out" &
    dump_pid=$!
    pids="$pids $dump_pid"
    wait_for "candump to bind" receivers_above "$before"
}

# start_dbc_recorder FILE: candump -L of vehicle.dbc's ids only (so a flood of foreign ids
# does not swamp the recorder itself), with an 8 MiB buffer, reporting its own drops (-d).
start_dbc_recorder() {
    start_candump "$1" -d -r 8388608 \
        "$iface,1A0:7FF,1A1:7FF,1B0:7FF,1B1:7FF,1C0:7FF,300:7FF,301:7FF,302:7FF,303:7FF,304:7FF,310:7FF"
}

# no_recorder_drops FILE: fail if the recorder reported dropping frames (its DROPCOUNT lines).
no_recorder_drops() {
    if grep -q DROPCOUNT "$1"; then
        echo "$0: the recorder (candump) itself dropped frames: $(grep DROPCOUNT "$1" | tail -n 1)" >&2
        exit 1
    fi
}

# no_daemon_drops STDERR_FILE: fail if the kernel dropped frames before the daemon read them
# (rx_dropped= in its last counters summary, from SO_RXQ_OVFL).
no_daemon_drops() {
    summary=$(grep "frames in=" "$1" | tail -n 1)
    case "$summary" in
        *" rx_dropped=0 "*) ;;
        *" rx_dropped="*)
            echo "$0: the kernel dropped frames before estimatord read them (it fell behind): $summary" >&2
            exit 1 ;;
        *) echo "$0: no counters summary with rx_dropped= in $1" >&2; exit 1 ;;
    esac
}

# stop_candump: stop the recorder once it has caught up, and let it flush. SIGINT ends candump
# at once, dropping whatever still waits in its socket's receive queue; on a starved machine
# that was the last second of a run (seen in the VM: 3,212 of 3,915 input frames recorded). So
# wait until its file has not grown for 0.6 s (at most 15 s) first.
stop_candump() {
    dump_out=/proc/$dump_pid/fd/1
    last=-1 still=0 n=0
    while [ "$still" -lt 2 ] && [ "$n" -lt 50 ]; do
        size=$(stat -L -c %s "$dump_out" 2>/dev/null || echo gone)
        [ "$size" = gone ] && break
        if [ "$size" = "$last" ]; then still=$((still + 1)); else still=0; fi
        last=$size n=$((n + 1))
        sleep 0.3
    done
    kill -INT "$dump_pid"
    wait "$dump_pid" 2>/dev/null
}

# start_daemon STDERR_FILE: estimatord run on $iface, once its sockets are open.
start_daemon() {
    "$bin/estimatord" run --config "$config" --bus "can:$iface" 2> "$1" &
    daemon_pid=$!
    pids="$pids $daemon_pid"
    wait_for "estimatord to open $iface" grep -q "estimating on can:$iface" "$1"
}

# stop_daemon: SIGTERM, which must end it cleanly with exit status 0.
stop_daemon() {
    kill -TERM "$daemon_pid"
    status=0
    wait "$daemon_pid" || status=$?
    if [ "$status" -ne 0 ]; then
        echo "$0: estimatord exited with status $status after SIGTERM; its log:" >&2
        tail -n 20 "$work/estimatord.stderr" >&2
        exit 1
    fi
    echo "$0: estimatord exited 0 on SIGTERM"
}

# replay_inputs RECORDED OUT: estimatord replay of RECORDED's input frames only.
replay_inputs() {
    "$bin/e2e-check" inputs "$1" > "$work/recorded-inputs.log" || exit 1
    "$bin/estimatord" replay --config "$config" --input "$work/recorded-inputs.log" --output "$2" \
        2> "$work/replay.stderr" || {
        echo "$0: estimatord replay failed:" >&2
        tail -n 20 "$work/replay.stderr" >&2
        exit 1
    }
}
