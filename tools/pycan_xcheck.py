#!/usr/bin/env python3
"""Reads logs leafhil wrote with python-can's own readers and prints every message as a JSON
line {"t", "id", "ext", "fd", "remote", "error", "data", "channel"}, so a test compares them
with what leafhil wrote. usage: pycan_xcheck.py FILE.log|FILE.asc"""
import json
import sys

import can


def main():
    path = sys.argv[1]
    reader = can.ASCReader(path) if path.endswith(".asc") else can.CanutilsLogReader(path)
    n = 0
    for m in reader:
        print(json.dumps({
            "t": m.timestamp, "id": m.arbitration_id, "ext": m.is_extended_id,
            "fd": m.is_fd, "remote": m.is_remote_frame, "error": m.is_error_frame,
            "data": bytes(m.data).hex(), "channel": str(m.channel),
        }))
        n += 1
    print(f"pycan_xcheck: {n} messages from {path}", file=sys.stderr)
    return 0 if n else 1


if __name__ == "__main__":
    sys.exit(main())
