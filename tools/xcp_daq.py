#!/usr/bin/env python3
"""Measures a running `leafhil run --xcp udp:…` by DAQ with pyxcp, someone else's master:
a list of every input and output port on event 0 (the loop's cycle) with timestamps, and a
list of the runtime `cycle` value on event 1 (every tenth cycle), for SECONDS. pyxcp
allocates the lists, packs the ODTs and decodes the DTOs itself. Writes OUT (JSON): what
GET_DAQ_PROCESSOR_INFO and the event infos said, the transport counters of every DTO (to
count lost steps), and each sample as (timestamp [ns], the values' IEEE 754 bits) so the
Rust test (tests/xcp.rs) compares them with `loop.csv` bit for bit. pyxcp hands out each
timestamp relative to the list's first (widened past the 32-bit wrap); the first DTO's own
timestamp field, as it came off the wire, anchors them to the loop's clock.

With SECRET (the HIL config's `[xcp] secret`), DAQ is unlocked with pyxcp's own seed-and-key
hook first.

usage: xcp_daq.py PORT N_INPUTS N_OUTPUTS CYCLE_INDEX SECONDS OUT [SECRET]
"""
import json
import struct
import sys
import time

from leafhil_xcp import INPUTS, OUTPUTS, RUNTIME, application
from pyxcp import Master
from pyxcp.daq_stim import DaqList, DaqOnlinePolicy

port, n_in, n_out, cycle_i = (int(a) for a in sys.argv[1:5])
seconds, out_path = float(sys.argv[5]), sys.argv[6]
secret = sys.argv[7].encode() if len(sys.argv) > 7 else None
app = application(port, secret)

ports = [(f"in{i}", INPUTS + 8 * i, 0, "F64") for i in range(n_in)]
ports += [(f"out{i}", OUTPUTS + 8 * i, 0, "F64") for i in range(n_out)]
LISTS = [
    DaqList("ports", 0, False, True, ports, 0, 1),
    DaqList("decimated", 1, False, True, [("cycle", RUNTIME + 8 * cycle_i, 0, "F64")], 0, 1),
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
        bits = {n: struct.unpack("<Q", struct.pack("<d", v))[0] for n, v in zip(names, payload)}
        self.samples[daq_list].append((timestamp1, bits))

    def finalize(self):
        pass


policy = Collect(LISTS)
with Master("eth", config=app, policy=policy) as x:
    c = x.connect()
    info = {"daq": bool(c.resource.daq)}
    if secret:
        info["daq_locked"] = bool(x.getStatus().resourceProtectionStatus.daq)
        x.cond_unlock("DAQ")
        info["daq_unlocked"] = not x.getStatus().resourceProtectionStatus.daq
    dpi = x.getDaqProcessorInfo()
    info["config_type"] = str(dpi.daqProperties.daqConfigType)
    info["max_event_channel"] = dpi.maxEventChannel
    ev = [x.getDaqEventInfo(i) for i in range(dpi.maxEventChannel)]
    info["event_cycles"] = [(e.eventChannelTimeCycle, str(e.eventChannelTimeUnit)) for e in ev]
    policy.setup()
    policy.start()
    time.sleep(seconds)
    policy.stop()
    x.disconnect()

counters = policy.counters
lost = sum((b - a - 1) % 65536 for a, b in zip(counters, counters[1:]))
out = {
    **info,
    "first_pids": list(policy.first_pids()),
    "dtos": len(counters),
    "lost_counter_steps": lost,
    "first_raw_us": policy.first_raw_us,
    "events": policy.events,
    "ports": [[ts, [s[n] for n, *_ in ports]] for ts, s in policy.samples[0]],
    "decimated": [[ts, s["cycle"]] for ts, s in policy.samples[1]],
}
with open(out_path, "w") as f:
    json.dump(out, f)
print(json.dumps({"samples": len(out["ports"]), "dtos": out["dtos"], "lost": lost}))
