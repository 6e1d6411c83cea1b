#!/usr/bin/env python3
"""Talks to a running `leafhil run --xcp udp:…` with pyxcp, someone else's XCP master, and
prints what it saw as JSON: CONNECT's report, GET_ID, a tunable read by SHORT_UPLOAD at the
address leafhil's memory map gives it, a DOWNLOAD of a new value read back, an output port,
BUILD_CHECKSUM, and the error codes of a download of the wrong length, of a value outside the
tunable's range and of a write outside a characteristic. The Rust test (tests/xcp.rs) asserts.

With SECRET (the HIL config's `[xcp] secret`), first the seed and key: a download while
calibration is locked, a wrong key, then pyxcp's own unlock with the key function below.

usage: xcp_check.py PORT TUNABLE_INDEX OUTPUT_INDEX NEW_VALUE [SECRET]
"""
import json
import struct
import sys

from leafhil_xcp import OUTPUTS, TUNABLES, application
from pyxcp import Master
from pyxcp.types import XcpResponseError

port, ti, oi, new = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
secret = sys.argv[5].encode() if len(sys.argv) > 5 else None
app, _ = application(port, secret)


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
    if secret:
        out["locked"] = bool(x.getStatus().resourceProtectionStatus.calpag)
        x.setMta(at)
        out["err_locked_download"] = code(lambda: x.download(struct.pack("<d", new)))
        out["seed_length"] = x.getSeed(0, 1).length
        out["err_wrong_key"] = code(lambda: x.unlock(16, bytes(16)))
        x.connect()  # a wrong key ends the session
        x.cond_unlock()
        out["unlocked"] = not x.getStatus().resourceProtectionStatus.calpag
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
