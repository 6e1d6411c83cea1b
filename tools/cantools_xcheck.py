#!/usr/bin/env python3
"""Cross-checks leafhil's DBC packing with cantools.

stdin: JSON lines {"message", "data" (hex), "values" {signal: physical}} encoded by leafhil.
Each is decoded with cantools and compared; then cantools encodes its own random values and
prints them as JSON lines for leafhil to decode. Exit 1 on the first disagreement.
usage: cantools_xcheck.py DBC [COUNT_PER_MESSAGE]
"""
import json
import random
import sys

import cantools


def main():
    db = cantools.database.load_file(sys.argv[1])
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 100
    checked = 0
    for line in sys.stdin:
        rec = json.loads(line)
        msg = db.get_message_by_name(rec["message"])
        got = msg.decode(bytes.fromhex(rec["data"]), decode_choices=False)
        for name, want in rec["values"].items():
            sig = msg.get_signal_by_name(name)
            if abs(got[name] - want) > abs(sig.scale) / 2 + 1e-9:
                print(f"MISMATCH {rec['message']}.{name}: leafhil wrote {want}, cantools read {got[name]} from {rec['data']}", file=sys.stderr)
                return 1
            checked += 1
    rng = random.Random(4242)
    for msg in db.messages:
        mux = [s for s in msg.signals if s.is_multiplexer]
        for _ in range(count):
            values = {}
            sel = None
            if mux:
                ids = sorted({i for s in msg.signals for i in (s.multiplexer_ids or [])})
                sel = rng.choice(ids)
                values[mux[0].name] = sel
            for s in msg.signals:
                if s.is_multiplexer:
                    continue
                if s.multiplexer_ids and sel not in s.multiplexer_ids:
                    continue
                lo, hi = s.minimum, s.maximum
                steps = int((hi - lo) / s.scale)
                values[s.name] = lo + s.scale * rng.randint(0, steps)
            data = msg.encode(values, strict=False)
            print(json.dumps({"message": msg.name, "data": data.hex(), "values": values}))
    print(f"cantools_xcheck: {checked} leafhil values decoded by cantools", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
