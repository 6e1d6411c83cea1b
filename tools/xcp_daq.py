#!/usr/bin/env python3
"""Measures a running `leafhil run --xcp …` by DAQ with pyxcp, someone else's master, over
XCP on UDP or XCP on CAN. SPEC is one JSON object:

  target    a UDP port, or "can:IFACE:MASTER_ID:SLAVE_ID" (see tools/leafhil_xcp.py)
  event     the event channel of the ports' list (0: every cycle, 1: every tenth)
  inputs, outputs   the port indices to measure (float64 at leafhil's addresses)
  cycle     the runtime index of `cycle`, measured on event 1 in a second list
  seconds   how long to measure
  out       where to write what it saw (JSON)
  secret    optional: unlock DAQ with leafhil's key first (pyxcp's own seed-and-key hook)
  download  optional {"index": i, "value": v}: write tunable i with pyxcp's `push` (in parts
            where a frame is short) and read it back with `fetch`, before measuring
  halves    optional: measure each float64 as its two 32-bit halves (U32 at its address and
            4 on), as classic CAN needs: an 8-byte entry does not fit a 7-byte ODT

pyxcp allocates the lists, packs the ODTs and decodes the DTOs itself. OUT holds what
GET_DAQ_PROCESSOR_INFO and the event infos said, the transport counter of every DTO (on UDP;
to count lost steps), and each sample as (timestamp [ns], the values' IEEE 754 bits) so the
Rust tests (tests/xcp.rs, tests/vcan.rs) compare them with `loop.csv` bit for bit. pyxcp
hands out each timestamp relative to the list's first (widened past the 32-bit wrap); the
first DTO's own timestamp field, as it came off the wire, anchors them to the loop's clock.

usage: xcp_daq.py SPEC
"""
import json
import struct
import sys
import time

from leafhil_xcp import INPUTS, OUTPUTS, RUNTIME, TUNABLES, application
from pyxcp import Master
from pyxcp.daq_stim import DaqList, DaqOnlinePolicy

spec = json.loads(sys.argv[1])
secret = spec["secret"].encode() if spec.get("secret") else None
app, layer = application(spec["target"], secret)

ports = [(f"in{i}", INPUTS + 8 * i) for i in spec["inputs"]]
ports += [(f"out{i}", OUTPUTS + 8 * i) for i in spec["outputs"]]
halves = bool(spec.get("halves"))


def measurements(values):
    """pyxcp's measurements of (name, address) float64s: whole, or as two U32 halves."""
    if halves:
        return [m for n, a in values for m in ((n + ".lo", a, 0, "U32"), (n + ".hi", a + 4, 0, "U32"))]
    return [(n, a, 0, "F64") for n, a in values]


def bits(s, name):
    """A float64's IEEE 754 bits from a decoded sample (joined from its halves)."""
    if halves:
        return s[name + ".lo"] | (s[name + ".hi"] << 32)
    return s[name]


LISTS = [
    DaqList("ports", spec["event"], False, True, measurements(ports), 0, 1),
    DaqList("decimated", 1, False, True, measurements([("cycle", RUNTIME + 8 * spec["cycle"])]), 0, 1),
]


class Collect(DaqOnlinePolicy):
    """Every decoded sample, and the transport counter of every DTO as it arrived."""

    def initialize(self):
        self.samples = {0: [], 1: []}
        self.counters = []
        self.events = []
        self.first_raw_us = None

    def feed(self, category, counter, timestamp, payload):
        if str(category).endswith("DAQ"):
            self.counters.append(counter)
            p = bytes(payload)
            # ODT 0 of list 0 (PID 0): the timestamp follows the identifier.
            if self.first_raw_us is None and p[0] == 0:
                self.first_raw_us = struct.unpack("<I", p[1:5])[0]
        elif str(category).endswith("EVENT"):
            self.events.append(bytes(payload).hex())
        return super().feed(category, counter, timestamp, payload)

    def on_daq_list(self, daq_list, timestamp0, timestamp1, payload):
        names = [h[0] for h in self.daq_lists[daq_list].headers]
        as_bits = lambda v: v if isinstance(v, int) else struct.unpack("<Q", struct.pack("<d", v))[0]
        self.samples[daq_list].append((timestamp1, {n: as_bits(v) for n, v in zip(names, payload)}))

    def finalize(self):
        pass


policy = Collect(LISTS)
with Master(layer, config=app, policy=policy) as x:
    c = x.connect()
    if x.slaveProperties.optionalCommMode:
        x.getCommModeInfo()  # what `push` needs: no master block mode
    info = {"daq": bool(c.resource.daq), "max_cto": c.maxCto, "max_dto": c.maxDto}
    if secret:
        info["daq_locked"] = bool(x.getStatus().resourceProtectionStatus.daq)
        x.cond_unlock("DAQ")
        info["daq_unlocked"] = not x.getStatus().resourceProtectionStatus.daq
    if spec.get("download"):
        at = TUNABLES + 8 * spec["download"]["index"]
        x.push(at, 0, struct.pack("<d", spec["download"]["value"]))
        x.setMta(at)
        info["tunable_after"] = struct.unpack("<d", x.fetch(8))[0]
    dpi = x.getDaqProcessorInfo()
    info["config_type"] = str(dpi.daqProperties.daqConfigType)
    info["max_event_channel"] = dpi.maxEventChannel
    ev = [x.getDaqEventInfo(i) for i in range(dpi.maxEventChannel)]
    info["event_cycles"] = [(e.eventChannelTimeCycle, str(e.eventChannelTimeUnit)) for e in ev]
    policy.setup()
    policy.start()
    time.sleep(spec["seconds"])
    policy.stop()
    x.disconnect()

counters = policy.counters
# XCP on CAN has no transport counter (pyxcp gives 0): nothing to count there.
lost = sum((b - a - 1) % 65536 for a, b in zip(counters, counters[1:])) if layer == "eth" else 0
out = {
    **info,
    "first_pids": list(policy.first_pids()),
    "dtos": len(counters),
    "lost_counter_steps": lost,
    "first_raw_us": policy.first_raw_us,
    "events": policy.events,
    "ports": [[ts, [bits(s, n) for n, _ in ports]] for ts, s in policy.samples[0]],
    "decimated": [[ts, bits(s, "cycle")] for ts, s in policy.samples[1]],
}
with open(spec["out"], "w") as f:
    json.dump(out, f)
print(json.dumps({"samples": len(out["ports"]), "dtos": out["dtos"], "lost": lost}))
