#!/usr/bin/env python3
"""Polls a running `leafhil run --xcp udp:127.0.0.1:PORT` as hard as one UDP client can:
SHORT_UPLOAD of 248 bytes (31 output ports) in a loop for DURATION seconds, and prints the
rate. Run it beside `leafhil run … --jitter-json J.json` to see what an XCP master costs the
loop (docs/benchmarks.md).

usage: xcp-poll.py PORT DURATION_S
"""
import socket
import struct
import sys
import time

port, dur = int(sys.argv[1]), float(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(2)
ctr = 0


def ask(p):
    global ctr
    s.sendto(struct.pack("<HH", len(p), ctr) + p, ("127.0.0.1", port))
    ctr = (ctr + 1) & 0xFFFF
    return s.recv(2048)[4:]


assert ask(b"\xff\x00")[0] == 0xFF, "CONNECT refused"
n, t0 = 0, time.time()
while time.time() - t0 < dur:
    r = ask(bytes([0xF4, 248, 0, 0]) + struct.pack("<I", 0x0002_0000))
    assert r[0] == 0xFF, r
    n += 1
print(f"{n} uploads of 248 bytes in {dur:g} s: {n / dur:.0f}/s")
