"""What the pyxcp tools share: leafhil's seed-and-key function and a pyxcp application for
XCP on UDP to a slave on this machine. Imported by tools/xcp_check.py and tools/xcp_daq.py
(Python puts the script's directory on the path)."""
import hashlib
import hmac

from pyxcp.config import create_application_from_config, set_application

INPUTS = 0x0001_0000
OUTPUTS = 0x0002_0000
RUNTIME = 0x0003_0000
TUNABLES = 0x0004_0000


def key_function(secret):
    """leafhil's key for a seed: HMAC-SHA256(secret, seed), its first 16 bytes (docs/xcp.md),
    in the shape pyxcp's seed-and-key hook takes."""

    def key_for(resource, seed):
        return hmac.new(secret, bytes(seed), hashlib.sha256).digest()[:16]

    return key_for


def application(target, secret=None):
    """A pyxcp application for TARGET: a UDP port on 127.0.0.1 (an int or its digits), or
    `can:IFACE:MASTER_ID:SLAVE_ID` (SocketCAN; IDs as the HIL config's `[xcp.can]` writes
    them, bit 31 for 29-bit), or `canfd:…` the same in CAN FD frames. SECRET (bytes) installs leafhil's key function. pyxcp's error
    handler retries and then exits on some codes; without it an error packet is an
    XcpResponseError carrying the slave's code, which the tools check."""
    general = {"disable_error_handling": True}
    if secret:
        general["seed_n_key_function"] = key_function(secret)
    target = str(target)
    if target.startswith(("can:", "canfd:")):
        kind, iface, master, slave = target.split(":")
        transport = {
            "layer": "CAN",
            "CAN": {
                "interface": "socketcan",
                "channel": iface,
                "can_id_master": int(master, 0),
                "can_id_slave": int(slave, 0),
                "fd": kind == "canfd",
                "max_dlc_required": False,
            },
        }
        layer = "can"
    else:
        transport = {"Eth": {"host": "127.0.0.1", "port": int(target), "protocol": "UDP", "ipv6": False}}
        layer = "eth"
    app = create_application_from_config({"General": general, "Transport": transport})
    set_application(app)
    return app, layer
