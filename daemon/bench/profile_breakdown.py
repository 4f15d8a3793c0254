#!/usr/bin/env python3
"""Share of the samples of `estimatord replay` per stage, from inferno-collapse-perf output.

    profile_breakdown.py FOLDED [FRAMES]

With perf's cpu-clock event the folded counts are sample periods in ns, so the time per stage
is printed too, and per input frame when FRAMES is given.

Each stack is put in one stage. Tracing and I/O win wherever they appear in a stack (a write
syscall under the output formatter is I/O, not formatting); otherwise the outermost stage
frame names the stage, so the estimators called by the pipeline count as pipeline. The
pipeline is split into its parts by the next frame down. Anything else (the async runtime, the
replay loop itself, start-up) is "glue / start-up".
"""
import re
import sys
from collections import Counter

# Checked leaf-first: the innermost match names the stage.
INNER = [
    ("tracing", re.compile(r"tracing_core::|tracing_subscriber::|tracing::")),
    ("I/O (read, write, syscalls, blocking pool)", re.compile(
        r"_\[k\]$|__libc_(read|write)|libc_write|libc_read|tokio-rt-worker|"
        r"std::io::Write|std::io::Read|<std::fs::File|<&std::fs::File|"
        r"tokio::fs::|tokio::io::blocking|BufWriter.*flush|poll_fill_buf|fill_buf|"
        r"replay::write_out|std::fs::File as std::io::Read")),
]
# Checked root-first: the outermost match names the stage.
OUTER = [
    ("candump line parse", re.compile(
        r"canbus::candump::parse_|LogSource.*::(read_line|next_parsed)|"
        r"replay::Lines.*::next|replay::find_newline")),
    ("output format (candump lines)", re.compile(
        r"canbus::candump::format_|LogSink.*::send|LineFormatter")),
    ("pipeline", re.compile(r"estimatord::pipeline::Pipeline::on_(frame|tick)")),
]
PIPELINE_PARTS = [
    # The fusion's extrapolation to the frame's time (`vehicle_speed`) is estimator work.
    ("pipeline: estimators + fusion", re.compile(
        r"Pipeline::(apply_input|refresh_vehicle_speed|vehicle_speed|advance_fusion)|"
        r"step_wheel|checked_step|observer::")),
    ("pipeline: output encode + E2E protect", re.compile(
        r"Pipeline::(emit|value_of|mode|fused)|FieldEncoder|"
        r"encode_value|Signal::encode|E2e::protect|Frame::from_padded")),
    ("pipeline: input checks + decode", re.compile(
        r"Pipeline::check_input|E2e::check|Signal::decode|CounterTracker")),
]


def stage(frames):
    for name, pat in INNER:
        if any(pat.search(f) for f in frames):
            return name
    for name, pat in OUTER:
        for i, f in enumerate(frames):
            if pat.search(f):
                if name != "pipeline":
                    return name
                for part, ppat in PIPELINE_PARTS:
                    if any(ppat.search(g) for g in frames[i + 1:]):
                        return part
                return "pipeline: other (timeouts, dispatch)"
    return "glue / start-up (runtime, loop, config)"


def main():
    totals = Counter()
    for line in open(sys.argv[1]):
        stack, _, count = line.rstrip("\n").rpartition(" ")
        totals[stage(stack.split(";"))] += int(count)
    whole = sum(totals.values())
    frames = int(sys.argv[2]) if len(sys.argv) > 2 else None
    for name, n in sorted(totals.items(), key=lambda kv: -kv[1]):
        per_frame = f"  {n / frames:6.0f} ns/frame" if frames else ""
        print(f"{100 * n / whole:5.1f} %  {n / 1e6:7.1f} ms{per_frame}  {name}")
    per_frame = f"  {whole / frames:6.0f} ns/frame" if frames else ""
    print(f"100.0 %  {whole / 1e6:7.1f} ms{per_frame}  all samples")


if __name__ == "__main__":
    main()
