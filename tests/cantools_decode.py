#!/usr/bin/env python3
"""Decode a candump -L log with cantools, independently of the project's Rust codec.

Usage: cantools_decode.py DBC LOG

Loads DBC with cantools (strict), reads LOG with cantools' own log reader, and prints one
line per frame:

    LINE TIME_US ID MESSAGE SIGNAL=PHYSICAL:RAW SIGNAL=PHYSICAL:RAW ...

TIME_US is the timestamp cantools parsed, in whole microseconds since the epoch.
PHYSICAL is cantools' scaled value (choices not applied) as Python's repr, which reads
back as the same double; RAW is the unscaled integer. Any line cantools cannot parse, and
any frame whose id the DBC does not know, is an error (exit status 1).
"""

import sys
from datetime import datetime, timedelta, timezone

import cantools
from cantools.logreader import Parser


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    db = cantools.database.load_file(sys.argv[1], strict=True)
    with open(sys.argv[2], encoding="ascii") as log:
        lines = log.read().splitlines()
    parser = Parser()
    epoch = datetime(1970, 1, 1, tzinfo=timezone.utc)
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        frame = parser.parse(line)
        if frame is None:
            print(f"line {number}: cantools cannot parse {line!r}", file=sys.stderr)
            return 1
        try:
            message = db.get_message_by_frame_id(frame.frame_id)
        except KeyError:
            print(f"line {number}: id {frame.frame_id:#x} is not in the DBC", file=sys.stderr)
            return 1
        physical = message.decode(frame.data, decode_choices=False, scaling=True)
        raw = message.decode(frame.data, decode_choices=False, scaling=False)
        fields = " ".join(f"{name}={physical[name]!r}:{raw[name]}" for name in physical)
        time_us = (frame.timestamp - epoch) // timedelta(microseconds=1)
        print(f"{number} {time_us} {frame.frame_id} {message.name} {fields}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
