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


def application(port, secret=None):
    """A pyxcp application for 127.0.0.1:PORT over UDP, the key function of SECRET (bytes)
    installed if given. pyxcp's error handler retries and then exits on some codes; without it
    an error packet is an XcpResponseError carrying the slave's code, which the tools check."""
    general = {"disable_error_handling": True}
    if secret:
        general["seed_n_key_function"] = key_function(secret)
    app = create_application_from_config(
        {
            "General": general,
            "Transport": {"Eth": {"host": "127.0.0.1", "port": port, "protocol": "UDP", "ipv6": False}},
        }
    )
    set_application(app)
    return app
