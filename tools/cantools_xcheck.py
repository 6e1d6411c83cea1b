#!/usr/bin/env python3
"""Cross-checks leafhil's DBC packing and E2E CRC with independent implementations.

stdin: JSON lines {"message", "data" (hex), "values" {signal: physical}} encoded by leafhil,
optionally with "crc": {"signal", "data_id" (hex bytes), "byte"} for an E2E-protected frame.
Each is decoded with cantools and compared; a CRC is recomputed here bit by bit over the data
ID bytes then the payload without the CRC's bytes: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF,
xorout 0xFF, no reflection) for an 8-bit CRC signal, CRC-16/CCITT-FALSE (poly 0x1021, init
0xFFFF, no xorout, no reflection) for a 16-bit one, the width as cantools reads it. Then cantools encodes its own random values for every
message and prints them as JSON lines for leafhil to decode. Exit 1 on the first disagreement.
usage: cantools_xcheck.py DBC [COUNT_PER_MESSAGE]
"""
import json
import random
import sys

import cantools


def crc8_sae_j1850(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def crc16_ccitt_false(data):
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def close(sig, got, want):
    if sig.is_float:
        return abs(got - want) <= 1e-6 * abs(want) + 1e-9
    return abs(got - want) <= abs(sig.scale) / 2 + 1e-9 + 1e-12 * abs(want)


def random_value(rng, s):
    lo, hi = s.minimum, s.maximum
    if lo is None or hi is None or not lo < hi:
        if s.is_float:
            lo, hi = -1000.0, 1000.0
        else:
            bits = min(s.length, 52)
            rlo, rhi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if s.is_signed else (0, (1 << bits) - 1)
            return s.offset + s.scale * rng.randint(rlo, rhi)
    if s.is_float:
        return rng.uniform(lo, hi)
    steps = int((hi - lo) / s.scale)
    return lo + s.scale * rng.randint(0, min(steps, 1 << 52))


def load(path):
    """cantools refuses a whole file over one message whose ID cannot be a frame (an 11-bit ID
    above 0x7FF, bits 29-30 set); leafhil refuses only those messages. Drop them here, count
    them, and load the rest."""
    raw = open(path, "rb").read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("cp1252")
    out, dropped, skip = [], [], False
    for line in text.splitlines():
        t = line.split()
        if t and t[0] == "BO_":
            i = int(t[1]) if len(t) > 1 and t[1].isdigit() else 0
            skip = (i & 0x80000000 == 0 and i > 0x7FF) or (i & 0x80000000 and i & 0x60000000)
            skip = skip and t[2].rstrip(":") != "VECTOR__INDEPENDENT_SIG_MSG"
            if skip:
                dropped.append(t[2].rstrip(":"))
                continue
        elif t and t[0] == "SG_" and skip:
            continue
        else:
            skip = False
        out.append(line)
    db = cantools.database.load_string("\n".join(out), database_format="dbc", strict=False)
    return db, dropped


def main():
    db, dropped = load(sys.argv[1])
    print(f"cantools_xcheck: dropped messages with IDs that cannot be frames: {sorted(dropped)}", file=sys.stderr)
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 100
    checked = crcs = 0
    for line in sys.stdin:
        rec = json.loads(line)
        msg = db.get_message_by_name(rec["message"])
        data = bytes.fromhex(rec["data"])
        got = msg.decode(data, decode_choices=False, scaling=True, allow_truncated=False)
        for name, want in rec["values"].items():
            sig = msg.get_signal_by_name(name)
            if not close(sig, got[name], want):
                print(f"MISMATCH {rec['message']}.{name}: leafhil wrote {want}, cantools read {got[name]} from {rec['data']}", file=sys.stderr)
                return 1
            checked += 1
        if "crc" in rec:
            c = rec["crc"]
            width = msg.get_signal_by_name(c["signal"]).length
            skip = range(c["byte"], c["byte"] + width // 8)
            payload = bytes(b for i, b in enumerate(data) if i not in skip)
            crc = {8: crc8_sae_j1850, 16: crc16_ccitt_false}[width]
            want = crc(bytes.fromhex(c["data_id"]) + payload)
            if got[c["signal"]] != want:
                print(f"CRC MISMATCH {rec['message']}: leafhil {got[c['signal']]:#04x}, reference {want:#04x} over {c['data_id']}+{payload.hex()}", file=sys.stderr)
                return 1
            crcs += 1
    rng = random.Random(4242)
    skipped = 0
    for msg in db.messages:
        muxes = [s for s in msg.signals if s.is_multiplexer]
        for _ in range(count):
            values = {}
            sel = None
            if len(muxes) == 1:
                ids = sorted({i for s in msg.signals for i in (s.multiplexer_ids or [])})
                sel = rng.choice(ids) if ids else 0
                values[muxes[0].name] = sel
            for s in msg.signals:
                if s.is_multiplexer and len(muxes) == 1:
                    continue
                if s.multiplexer_ids and sel not in s.multiplexer_ids:
                    continue
                values[s.name] = random_value(rng, s)
            try:
                data = msg.encode(values, strict=False, scaling=True)
            except Exception:  # cantools cannot encode this layout either
                skipped += 1
                continue
            print(json.dumps({"message": msg.name, "data": data.hex(), "values": values}))
    print(f"cantools_xcheck: {checked} leafhil values decoded by cantools, {crcs} CRCs recomputed, {skipped} frames cantools could not encode", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
