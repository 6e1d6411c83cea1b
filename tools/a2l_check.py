#!/usr/bin/env python3
"""Reads an A2L with pya2ldb (PyPI), a parser that is not leafhil's writer, and prints every
MEASUREMENT's and CHARACTERISTIC's address (and a characteristic's limits) as JSON for
tests/xcp.rs to compare with leafhil's memory map.

usage: a2l_check.py FILE.a2l
"""
import json
import logging
import sys
import warnings

warnings.simplefilter("ignore")
logging.disable(logging.CRITICAL)

from pya2l import DB  # noqa: E402
import pya2l.model as model  # noqa: E402

s = DB().import_a2l(sys.argv[1], in_memory=True)
out = {
    "measurements": {
        m.name: {
            "address": m.ecu_address.address if m.ecu_address else None,
            "datatype": m.datatype,
            "conversion": m.conversion,
        }
        for m in s.query(model.Measurement).all()
    },
    "characteristics": {
        c.name: {"address": c.address, "lower": c.lowerLimit, "upper": c.upperLimit, "type": c.type}
        for c in s.query(model.Characteristic).all()
    },
}
print(json.dumps(out))
