"""leafhil in Python: the massless leaf-spring, equalizer and friction models of leafhil's
1 kHz loop, stepped over numpy arrays in Rust; the virtual bench, replays through the whole
stack, records and their bit-for-bit verification, the fit of a config to measured runs, and
design studies on this machine, on Ray or on Dask.

Every figure comes from leafhil's Rust libraries: this package translates, it does not
compute. Errors are :class:`LeafhilError` (or its :class:`ConfigError`, :class:`RecordError`)
carrying the library's message, which names the file, line, key and value.

>>> import leafhil, numpy as np
>>> m = leafhil.Model("config/rig_spring.toml")
>>> x = np.tile(m.default_inputs(), (1000, 1))
>>> y = m.run(x)                                 # (1000, len(m.output_names)), in Rust
"""

from ._native import (
    BENCH,
    BENCH_METRICS,
    CASE_METRICS,
    ConfigError,
    LeafhilError,
    Model,
    RecordError,
)
from ._api import bench, fit, read_record, replay, verify
from .study import study

__all__ = [
    "BENCH",
    "BENCH_METRICS",
    "CASE_METRICS",
    "ConfigError",
    "LeafhilError",
    "Model",
    "RecordError",
    "bench",
    "fit",
    "read_record",
    "replay",
    "study",
    "verify",
]
__version__ = "0.1.0"
