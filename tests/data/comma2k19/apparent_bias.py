#!/usr/bin/env python3
"""The accelerometer's apparent bias on the comma2k19 RAV4 drive, one-second windows.

Apparent bias = mean ACCEL_X (turned round: this car's reads backwards, see README.md)
minus the slope of the wheels' median speed over the same window. On a road of constant
grade it would stay put; how far it moves from one window to the next is what
`[sensors] accel_bias_walk_mps2_per_sqrt_s` must cover (examples/toyota-rav4-2017).

    pip install cantools
    python3 tests/data/comma2k19/apparent_bias.py
"""
import math
import pathlib
import statistics

import cantools

HERE = pathlib.Path(__file__).parent
WINDOW_S = 1.0


def slope(points):
    n = len(points)
    mt = sum(t for t, _ in points) / n
    mv = sum(v for _, v in points) / n
    num = sum((t - mt) * (v - mv) for t, v in points)
    den = sum((t - mt) ** 2 for t, _ in points)
    return num / den


def main():
    db = cantools.database.load_file(HERE / "toyota_new_mc_pt_generated.dbc", strict=False)
    wheels = db.get_message_by_name("WHEEL_SPEEDS")
    kinematics = db.get_message_by_name("KINEMATICS")
    accel, speed = [], []
    for line in open(HERE / "rav4-2017-segment40.log"):
        stamp, _, frame = line.split()
        t = float(stamp.strip("()"))
        can_id, data = frame.split("#")
        can_id, data = int(can_id, 16), bytes.fromhex(data)
        if can_id == kinematics.frame_id:
            accel.append((t, -kinematics.decode(data)["ACCEL_X"]))
        elif can_id == wheels.frame_id:
            d = wheels.decode(data)
            v = sorted(d[f"WHEEL_SPEED_{w}"] for w in ("FL", "FR", "RL", "RR"))
            speed.append((t, 0.5 * (v[1] + v[2]) / 3.6))
    t0, end = speed[0][0], speed[-1][0]
    bias = []
    t = t0
    while t + WINDOW_S <= end:
        w = [p for p in speed if t <= p[0] < t + WINDOW_S]
        a = [x for s, x in accel if t <= s < t + WINDOW_S]
        if len(w) > 5 and len(a) > 5:
            bias.append(sum(a) / len(a) - slope(w))
        t += WINDOW_S
    steps = [b - a for a, b in zip(bias, bias[1:])]
    print(f"{len(bias)} windows of {WINDOW_S} s")
    print(f"apparent bias: mean {statistics.mean(bias):+.2f}, spread (1σ) {statistics.pstdev(bias):.2f} m/s²")
    print(
        f"change per window: 1σ {statistics.pstdev(steps):.2f}, largest {max(map(abs, steps)):.2f} m/s²"
        f" (a random walk of {statistics.pstdev(steps) / math.sqrt(WINDOW_S):.2f} m/s² per √s)"
    )


if __name__ == "__main__":
    main()
