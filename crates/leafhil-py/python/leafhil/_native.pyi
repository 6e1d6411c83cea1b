"""Type stubs of leafhil's extension module (``leafhil._native``); the package re-exports
what a user calls."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

PathLike = Union[str, "os.PathLike[str]"]

BENCH: str
"""The case name that puts a design on the virtual bench: ``"bench"``."""
CASE_METRICS: List[str]
"""The metrics of a played case, in row order (units in their names)."""
BENCH_METRICS: List[str]
"""The metrics of the bench (SI rates: N/m, N·m/rad; stresses in MPa)."""

class LeafhilError(Exception):
    """An error of leafhil's libraries: the message names the file, line, key and value."""

class ConfigError(LeafhilError):
    """A config, load case or trace leafhil refuses."""

class RecordError(LeafhilError):
    """A record that cannot be read, is not whole, or cannot be written."""

class Model:
    """A leafhil model (a spring, a bogie, an assembly) built from a config path or its TOML
    text; stepped one row at a time or over a whole array in Rust, the GIL released. One
    thread at a time: a second caller during a ``run`` gets RuntimeError."""

    def __init__(self, config: PathLike) -> None:
        """``config``: a path, or TOML text (a ``str`` with a newline or an ``=``)."""
    @property
    def input_names(self) -> List[str]:
        """Input ports in column order (``z.z_mm``, ``z.mode`` …)."""
    @property
    def output_names(self) -> List[str]:
        """Output ports in column order (``z.fz_n``, ``front.leaf1.stress_mpa`` …)."""
    @property
    def input_units(self) -> List[str]:
        """Each input's unit (``mm``, ``N``, ``mrad``; ``""`` for a mode)."""
    @property
    def output_units(self) -> List[str]:
        """Each output's unit."""
    @property
    def ports_doc(
        self,
    ) -> Tuple[List[Tuple[str, str, float, str]], List[Tuple[str, str, float, str]]]:
        """(inputs, outputs), each port as (name, unit, default, doc)."""
    @property
    def axis_modes(self) -> List[Tuple[str, str]]:
        """(axis, mode input) pairs: the input is 0 for displacement, 1 for force control."""
    @property
    def tunables(self) -> List[Tuple[str, str, float, float, float, str]]:
        """(name, unit, min, max, value, doc) of what ``set`` changes."""
    @property
    def step_s(self) -> float:
        """The model's fixed step [s]."""
    @property
    def config_text(self) -> str:
        """The config the model was built from, every file it names inlined."""
    @property
    def source(self) -> str:
        """The config's path (``<text>`` when built from text)."""
    @property
    def last_status(self) -> Tuple[bool, int, bool]:
        """The last step's (converged, iterations, invalid_input)."""
    def default_inputs(self) -> npt.NDArray[np.float64]:
        """Every input at its default, in column order."""
    def step(
        self, inputs: Union[Sequence[float], npt.NDArray[np.float64], Dict[str, float]]
    ) -> npt.NDArray[np.float64]:
        """One step: a row of every input, or a dict of some (the rest at defaults)."""
    @overload
    def run(self, inputs: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    @overload
    def run(
        self, inputs: npt.NDArray[np.float64], *, status: bool
    ) -> Any: ...
    def reset(self) -> None:
        """Back to the state right after construction, tunables at their configured values."""
    def set(self, name: str, value: float) -> float:
        """Sets a tunable between steps; returns its old value. KeyError, ValueError."""
    def case_inputs(
        self, case: PathLike, text: Optional[str] = None
    ) -> npt.NDArray[np.float64]:
        """The (n, inputs) rows a load case or CSV trace plays into this model."""

def config_text(config: PathLike) -> Tuple[str, str]: ...
def bench(config: PathLike) -> Dict[str, Any]: ...
def replay(
    case: PathLike, config: PathLike, record: PathLike, rpc_map: Optional[PathLike] = None
) -> Dict[str, Any]: ...
def verify(record: PathLike) -> Dict[str, Any]: ...
def record_ports(record: PathLike, format: str) -> Tuple[List[Tuple[str, str]], List[Tuple[str, str]]]: ...
def fit(
    measured: Sequence[str],
    config: str,
    free: Sequence[str],
    targets: Optional[Sequence[str]] = None,
    starts: int = 3,
    threads: Optional[int] = None,
    rpc_map: Optional[str] = None,
) -> Dict[str, Any]: ...
def run_design(
    config_name: PathLike,
    config_text: str,
    settings: Sequence[Tuple[str, Any]],
    cases: Sequence[Tuple[str, PathLike, str]],
) -> List[Union[Dict[str, float], str]]: ...
def design_text(
    config_name: PathLike, config_text: str, settings: Sequence[Tuple[str, Any]]
) -> str: ...
