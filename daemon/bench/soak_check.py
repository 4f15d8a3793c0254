#!/usr/bin/env python3
"""Checks a soak run against the faults its scenario injected (daemon/bench/soak.sh, live-soak.sh).

    soak_check.py SCENARIO INPUT_LOG OUTPUT_LOG RSS_FILE SUMMARY_LINE START_S END_S

INPUT_LOG holds the input frames the daemon was given (one candump line each), OUTPUT_LOG the
frames it sent, RSS_FILE one VmRSS sample (kB) per line, SUMMARY_LINE the daemon's final
counters log line. Exit status 1 on any mismatch.

Wheel timeouts are checked against the gaps longer than SOAK_WHEEL_TIMEOUT_MS (default 50) in
INPUT_LOG's wheel-speed frames, two wheels per message: the injected dropouts, plus any stall of
a live sender (which merges with a dropout it falls into). A counter fault that follows a
silence of its message longer than SOAK_INPUT_TIMEOUT_MS (default 50) is expected to resync.
The daemon is assumed to run with the default `[estimator] max_counter_delta = 2`; set
MAX_COUNTER_DELTA in the environment when its config says otherwise. SOAK_END_TIMEOUTS: wheel
timeouts expected after the last frame (a live daemon outlives its input; 0 for a replay).
"""
import os, re, sys, tomllib
scenario, log, out, rss_file, summary, start, end = sys.argv[1:]
sc = tomllib.load(open(scenario, "rb"))
period_us = 10_000
cycles = int(round(sc["max_duration_s"] * 1e6)) // period_us
us = lambda s: int(round(s * 1e6))

def active_cycles(f):
    """Cycle indices (1-based, t = k * 10 ms) where the fault is active, as sim-bus defines it."""
    s, d = us(f["start_s"]), max(us(f.get("duration_s", 0.0)), period_us)
    rep = us(f["repeat_every_s"]) if "repeat_every_s" in f else None
    hit = []
    for k in range(1, cycles + 1):
        t = k * period_us
        if t < s:
            continue
        off = (t - s) % rep if rep else t - s
        if off < d:
            hit.append(k)
    return hit

faults = {f["kind"]: f for f in sc["fault"]}
n = {kind: active_cycles(f) for kind, f in faults.items()}
dropout_events = sum(1 for i, k in enumerate(n["dropout"]) if i == 0 or n["dropout"][i - 1] != k - 1)
copies = faults["burst"].get("copies", 3)
max_delta = int(os.environ.get("MAX_COUNTER_DELTA", "2"))
# A live daemon outlives its input: every wheel times out once after the last frame.
end_timeouts = int(os.environ.get("SOAK_END_TIMEOUTS", "0"))

# The daemon accepts an alive-counter step up to max_delta (the frames in between count as
# counter_lost) and rejects a larger one as counter_skipped. A corrupted frame does not advance
# the counter, so a run of L bad-checksum cycles makes the next good frame step by L + 1; each
# counter-jump cycle steps by jump + 1 (and the sequence continues from there).
jump = faults["counter-jump"].get("jump", 5)

c = dict(re.findall(r"(\w+)=(\d+)", summary))
c = {k: int(v) for k, v in c.items()}
wheel_timeouts = int(re.search(r"timeouts wheel=(\d+)", summary).group(1))
log_frames = 0
# Gaps on the bus longer than the wheel timeout, per wheel-speed message (two wheels each):
# the scenario's dropouts, plus, on a live bus, any stall of the sender or of the machine.
timeout_us = int(os.environ.get("SOAK_WHEEL_TIMEOUT_MS", "50")) * 1000
last_us, gaps = {}, {"1A0": 0, "1A1": 0}
# Every cycle sends the front message once, so the n-th one is cycle n, and a rear frame belongs
# to the cycle of the front frame before it. A rear gap that ends right after a dropout is that
# dropout (a stall inside it merges with it); any other is a stall. A stall can cross the timeout
# on the rear message only, when the pause falls between the two sends of a cycle (live soak run
# 4: front 48.7 ms, rear 52.1 ms), so the rear stalls are counted on their own.
dropout_cycles = set(n["dropout"])
front_cycle, rear_dropout_gaps = 0, 0
# After a message is silent for the input timeout the daemon forgets its counter, so the next
# frame resyncs whatever it holds. On a live bus a stall can do that just before a counter
# fault (live soak run 5: a 218 ms pause ahead of a jump), so the step is taken from the log.
input_timeout_us = int(os.environ.get("SOAK_INPUT_TIMEOUT_MS", "50")) * 1000
jump_cycles, bad_cycles = set(n["counter-jump"]), set(n["bad-checksum"])
last_good_front_us, last_pressure_us, bad_run = None, None, 0
steps = []  # the counter step of every fault frame the daemon classifies
resyncs = 0

def step_or_resync(step, last_seen_us, t_us):
    """Records a counter fault's step, or a resync when its message was silent before it."""
    global resyncs
    if last_seen_us is not None and t_us - last_seen_us > input_timeout_us:
        resyncs += 1
    else:
        steps.append(step)

for line in open(log):
    log_frames += 1
    parts = line.split()
    ident = parts[2].split("#", 1)[0] if len(parts) > 2 else ""
    if ident in ("1A0", "1A1", "1B0"):
        t_us = round(float(parts[0].strip("()")) * 1e6)
        if ident == "1B0":
            if front_cycle in jump_cycles:
                step_or_resync(jump + 1, last_pressure_us, t_us)
            last_pressure_us = t_us
            continue
        if ident == "1A0":
            front_cycle += 1
            if front_cycle in bad_cycles:
                bad_run += 1
            else:
                # The first good frame after a run of bad ones carries the counter step.
                if bad_run:
                    step_or_resync(bad_run + 1, last_good_front_us, t_us)
                bad_run = 0
                last_good_front_us = t_us
        if ident in last_us and t_us - last_us[ident] > timeout_us:
            gaps[ident] += 1
            if ident == "1A1" and front_cycle - 1 in dropout_cycles:
                rear_dropout_gaps += 1
        last_us[ident] = t_us
stalls = gaps["1A0"]
lost = sum(step - 1 for step in steps if step <= max_delta)
skipped = sum(1 for step in steps if step > max_delta)
rear_stalls = gaps["1A1"] - rear_dropout_gaps
out_frames = sum(1 for _ in open(out))
rss = [int(x) for x in open(rss_file) if x.strip()]

expected_in = 5 * cycles - len(n["dropout"]) + len(n["burst"]) * (copies - 1)
expected_rejected = (len(n["bad-checksum"]) + len(n["burst"]) * (copies - 1) + skipped
                     + 2 * len(n["sna"]))
checks = [
    ("frames in (log lines)", c["in"], log_frames),
    ("frames in (from the scenario)", c["in"], expected_in),
    ("accepted + rejected + ignored", c["accepted"] + c["rejected"] + c["ignored"], c["in"]),
    ("accepted = frames in - the rejections the faults cause", c["accepted"],
     expected_in - expected_rejected),
    ("frames out = lines written", c["out"], out_frames),
    ("frames sent = out", c["sent"], c["out"]),
    ("tx dropped", c["tx_dropped"], 0),
    ("malformed lines", c["malformed_lines"], 0),
    ("checksum: one per bad-checksum cycle", c["checksum"], len(n["bad-checksum"])),
    ("counter_repeated: (copies-1) per burst cycle", c["counter_repeated"], len(n["burst"]) * (copies - 1)),
    (f"counter_skipped: counter steps above max_counter_delta = {max_delta} (the jumps of "
     f"{jump})", c["counter_skipped"], skipped),
    ("counter_lost: frames missing behind accepted steps (one per bad-checksum cycle)",
     c["counter_lost"], lost),
    ("sna: FR speed + pressure frame per sna cycle", c["sna"], 2 * len(n["sna"])),
    ("dlc / range", c["dlc"] + c["range"], 0),
    ("bus gaps of the rear wheel speeds > timeout that end a dropout: one per dropout",
     rear_dropout_gaps, dropout_events),
    (f"wheel timeouts: two per gap of a wheel-speed message on the bus (+ {end_timeouts} after "
     "the last frame)", wheel_timeouts, 2 * (gaps["1A0"] + gaps["1A1"]) + end_timeouts),
    ("wheel resumes = timeouts during the run", c["resumes"], wheel_timeouts - end_timeouts),
    ("estimator resets", c["resets"], 0),
]
print(f"simulated {cycles * period_us / 1e6:.0f} s, {cycles} cycles, wall {float(end) - float(start):.1f} s")
print(f"faults injected (active cycles): bad-checksum {len(n['bad-checksum'])}, counter-jump "
      f"{len(n['counter-jump'])}, burst {len(n['burst'])} x{copies}, dropout {len(n['dropout'])} "
      f"cycles in {dropout_events} events, sna {len(n['sna'])}")
print(f"daemon: {summary.split('INFO', 1)[1].strip()}")
print(f"counter faults after a silence > {input_timeout_us // 1000} ms (resynced, not "
      f"classified): {resyncs}")
print(f"stalls (none are injected: on a live bus, the sender or the machine paused): {stalls} "
      f"gaps > {timeout_us // 1000} ms in the front wheel speeds, {rear_stalls} in the rear ones "
      f"outside the dropouts")
ok = True
for name, got, want in checks:
    good = got == want
    ok &= good
    print(f"  {'ok  ' if good else 'FAIL'} {name}: {got:,} (expected {want:,})")
if not rss:
    print("FAIL no RSS samples"); sys.exit(1)
tenth = rss[: max(1, len(rss) // 10)]
early = max(tenth)
print(f"RSS: {len(rss)} samples, start {rss[0]} kB, end {rss[-1]} kB, max {max(rss)} kB, "
      f"max of the first tenth {early} kB")
if rss[-1] > early * 1.10:
    ok = False
    print(f"  FAIL RSS grew from {early} kB to {rss[-1]} kB")
sys.exit(0 if ok else 1)
