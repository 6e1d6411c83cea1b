"""The bench, replays, records, verification and the fit: thin wrappers of the extension
module that add what is Python's (a DataFrame, a temporary folder, a file written)."""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import pandas as pd

from . import _native

PathLike = Union[str, "os.PathLike[str]"]


# The shortest decimal Rust wrote reads back to the same bits: pandas 3's default parser does
# that (and deprecates the argument); before it, only "round_trip" does.
_EXACT = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


def bench(config: PathLike) -> dict:
    """The virtual test bench of a spring (its rates, leaf stresses, shortening curve,
    friction loop), a bogie, or each part of an assembly by prefix: what
    ``leafhil bench --json`` prints, as a dict. Rates are SI (N/m, N·m/rad)."""
    return _native.bench(config)


def read_record(record: PathLike) -> pd.DataFrame:
    """A loop record (a folder with ``loop.csv`` and ``meta.json``) as a DataFrame: one row
    per loop cycle, the columns as ``loop.csv`` names them (``cycle``, ``t_ns``,
    ``in:<port>``, ``out:<port>``), every value read back to the bit it was written with.

    ``df.attrs`` carries ``meta`` (``meta.json``), ``units`` (column → unit), ``inputs`` and
    ``outputs`` (port names), ``record`` (the folder) and ``cut_short``: the run was never
    finalised (killed, a power loss); its rows are then the whole ones, a torn last line left
    out (``torn``: its line number), as ``verify`` treats them.
    """
    d = Path(record)
    meta_path = d / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise _native.RecordError(f"{meta_path}: no meta.json: not a loop record") from None
    except (OSError, ValueError) as e:
        raise _native.RecordError(f"{meta_path}: {e}") from None
    lp = d / "loop.csv"
    try:
        raw = lp.read_bytes()
    except OSError as e:
        raise _native.RecordError(f"{lp}: {e}") from None
    torn = None
    end = raw.rfind(b"\n")
    if end + 1 != len(raw):
        torn = raw.count(b"\n", 0, end + 1) + 1
        raw = raw[: end + 1]
    try:
        df = pd.read_csv(io.BytesIO(raw), **_EXACT)
    except (ValueError, pd.errors.ParserError) as e:
        raise _native.RecordError(f"{lp}: {e}") from None
    (ins, outs) = _native.record_ports(d, str(meta.get("format", "")))
    units = {"cycle": "", "t_ns": "ns"}
    units.update({f"in:{n}": u for n, u in ins})
    units.update({f"out:{n}": u for n, u in outs})
    df.attrs.update(
        meta=meta,
        units=units,
        inputs=[n for n, _ in ins],
        outputs=[n for n, _ in outs],
        record=str(d),
        cut_short="rows" not in meta,
        torn=torn,
    )
    return df


def replay(
    case: PathLike,
    config: PathLike = "config/hil.toml",
    record: Optional[PathLike] = None,
    rpc_map: Optional[PathLike] = None,
) -> pd.DataFrame:
    """Plays ``case`` (a load case or plant ``.toml``, a CSV trace, a candump/ASC/BLF log, an
    RPC-III file) through the whole stack in virtual time under the HIL config ``config``, as
    ``leafhil replay --iface sim`` does: rig player, DBC frames with CRC and alive counter,
    the in-process bus, the loop and the model. Returns the loop record as
    :func:`read_record` reads it, the case's statistics in ``df.attrs["stats"]``. The record
    is kept in ``record`` if given (a folder, created), else in a temporary folder removed
    after reading. A case that fails as the command line would fail it raises
    :class:`LeafhilError`."""
    tmp = None
    if record is None:
        tmp = tempfile.mkdtemp(prefix="leafhil-replay-")
        record = tmp
    try:
        stats = _native.replay(case, config, record, rpc_map)
        df = read_record(record)
        df.attrs["stats"] = stats
        if tmp is not None:
            df.attrs["record"] = None
        return df
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def verify(record: PathLike) -> dict:
    """Recomputes a loop record offline from its own ``model.toml`` and compares every output
    bit for bit. Returns ``{"ok", "cycles", "first_mismatch", "killed", "record"}``; ``ok``
    is False at the first output that differs (``first_mismatch`` says where). A record that
    is not whole raises :class:`RecordError`; one whose run was killed verifies its whole rows
    and says so in ``killed``."""
    return _native.verify(record)


def fit(
    measured: Union[PathLike, Sequence[PathLike]],
    config: PathLike,
    free: Sequence[str],
    *,
    targets: Optional[Sequence[str]] = None,
    starts: int = 3,
    threads: Optional[int] = None,
    rpc_map: Optional[PathLike] = None,
    output: Optional[PathLike] = None,
) -> dict:
    """Fits the keys ``free`` of ``config`` to the measured runs, as ``leafhil fit`` does:
    ``free`` items are ``"KEY=LO..HI"``, ``"KEY=*LO..HI"`` (a factor on the start values) or
    ``"delay_ms=LO..HI"``; ``targets`` are ``"PORT[=WEIGHT]"``. Returns the parameters (value,
    standard error, identifiable), the targets' RMS residuals, the cost and ``fitted_text``,
    the config with the fitted values written where the start values stood (written to
    ``output`` too, if given). Ctrl-C stops the search and raises KeyboardInterrupt."""
    if isinstance(measured, (str, os.PathLike)):
        measured = [measured]
    r = _native.fit(
        [os.fspath(m) for m in measured],
        os.fspath(config),
        list(free),
        list(targets) if targets else None,
        starts,
        threads,
        os.fspath(rpc_map) if rpc_map is not None else None,
    )
    if output is not None:
        Path(output).write_text(r["fitted_text"])
    return r


__all__: Sequence[Any] = ["bench", "fit", "read_record", "replay", "verify"]
