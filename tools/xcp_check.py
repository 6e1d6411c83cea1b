#!/usr/bin/env python3
"""Talks to a running `leafhil run --xcp udp:…` with pyxcp, someone else's XCP master, and
prints what it saw as JSON: CONNECT's report, GET_ID, a tunable read by SHORT_UPLOAD at the
address leafhil's memory map gives it, a DOWNLOAD of a new value read back, an output port,
BUILD_CHECKSUM, and the error codes of a download of the wrong length, of a value outside the
tunable's range and of a write outside a characteristic. The Rust test (tests/xcp.rs) asserts.

usage: xcp_check.py PORT TUNABLE_INDEX OUTPUT_INDEX NEW_VALUE
"""
import json
import struct
import sys

from pyxcp import Master
from pyxcp.config import create_application_from_config, set_application
from pyxcp.types import XcpResponseError

TUNABLES = 0x0004_0000
OUTPUTS = 0x0002_0000

port, ti, oi, new = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
# pyxcp's error handler retries and then exits on some codes; without it an error packet is
# an XcpResponseError carrying the slave's code, which is what is checked here.
app = create_application_from_config(
    {
        "General": {"disable_error_handling": True},
        "Transport": {"Eth": {"host": "127.0.0.1", "port": port, "protocol": "UDP", "ipv6": False}},
    }
)
set_application(app)


def code(f):
    try:
        f()
    except XcpResponseError as e:
        return int(e.get_error_code())
    return None


with Master("eth", config=app) as x:
    c = x.connect()
    out = {
        "max_cto": c.maxCto,
        "max_dto": c.maxDto,
        "byte_order": str(c.commModeBasic.byteOrder),
        "calpag": bool(c.resource.calpag),
        "daq": bool(c.resource.daq),
        "a2l_name": x.identifier(0x01),
        "ascii_id": x.identifier(0x00),
        "a2l_text": x.identifier(0x04),
    }
    at = TUNABLES + 8 * ti
    out["tunable_before"] = struct.unpack("<d", x.shortUpload(8, at))[0]
    x.setMta(at)
    x.download(struct.pack("<d", new))
    out["tunable_after"] = struct.unpack("<d", x.shortUpload(8, at))[0]
    out["output"] = struct.unpack("<d", x.shortUpload(8, OUTPUTS + 8 * oi))[0]
    x.setMta(OUTPUTS)
    cs = x.buildChecksum(8)
    out["checksum_type"] = str(cs.checksumType)
    x.setMta(at)
    out["err_short_download"] = code(lambda: x.download(b"\x00\x00\x00\x00"))
    x.setMta(at)
    out["err_out_of_limits"] = code(lambda: x.download(struct.pack("<d", 1e300)))
    x.setMta(OUTPUTS)
    out["err_write_measurement"] = code(lambda: x.download(struct.pack("<d", 1.0)))
    out["tunable_end"] = struct.unpack("<d", x.shortUpload(8, at))[0]
    x.disconnect()
print(json.dumps(out))
