"""Design studies: each design (a dict of config key paths and values written over
``config``) × each case (a load case, a CSV trace, or ``"bench"``) is one task; the tasks run
in batches on this machine's threads, on Ray, or on a Dask ``distributed`` cluster, and come
back as one DataFrame row each, in the same order and with the same bits on every engine.

The engines schedule; nothing here does. A batch is a contiguous run of tasks (a design's
cases together, so its model is built once), shipped with the config and the cases' text
put once into the engine's object store, so a worker needs none of the study's files.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import pandas as pd

from . import _native

ENGINES = ("local", "ray", "dask")

#: A case as a task carries it: (name, file, text).
CaseText = Tuple[str, str, str]


@dataclass
class CaseRun:
    """One case played into one design, for a metric function: the model (after the run),
    the inputs it was fed and the outputs it gave, one row per step."""

    design: Dict[str, Any]
    case: str
    model: Any
    inputs: np.ndarray
    outputs: np.ndarray

    def output(self, name: str) -> np.ndarray:
        """The output port ``name``'s column."""
        return self.outputs[:, self.model.output_names.index(name)]

    def input(self, name: str) -> np.ndarray:
        """The input port ``name``'s column."""
        return self.inputs[:, self.model.input_names.index(name)]


Metric = Union[str, Callable[[CaseRun], Union[float, Dict[str, float]]]]


def _case(c: Union[str, "os.PathLike[str]"]) -> CaseText:
    if isinstance(c, str) and c == _native.BENCH:
        return (_native.BENCH, "", "")
    p = Path(c)
    try:
        text = p.read_text()
    except OSError as e:
        raise _native.ConfigError(f"{p}: cannot read the case: {e}") from None
    return (p.stem, str(p), text)


def _split_metrics(metrics: Optional[Sequence[Metric]]) -> Tuple[Optional[List[str]], List[Callable]]:
    if metrics is None:
        return None, []
    known = set(_native.CASE_METRICS) | set(_native.BENCH_METRICS)
    names, funcs = [], []
    for m in metrics:
        if callable(m):
            funcs.append(m)
        elif m in known:
            names.append(m)
        else:
            raise ValueError(
                f"metric {m!r}: not one of leafhil's ({', '.join(_native.CASE_METRICS + _native.BENCH_METRICS)}) "
                "nor a function of a CaseRun"
            )
    return names, funcs


def _custom(func: Callable, run: CaseRun) -> Dict[str, float]:
    v = func(run)
    if isinstance(v, dict):
        return {str(k): float(x) for k, x in v.items()}
    return {getattr(func, "__name__", "metric"): float(v)}


def _run_design(payload, index: int, design: Dict[str, Any], js: List[int], names, funcs) -> List[Dict[str, Any]]:
    config_name, text, cases = payload
    chosen = [cases[j] for j in js]
    try:
        out = _native.run_design(config_name, text, list(design.items()), chosen)
    except Exception as e:  # a value no TOML takes: every case of the design fails with it
        out = [f"{type(e).__name__}: {e}"] * len(chosen)
    rows = []
    model = None
    for (name, file, case_text), got in zip(chosen, out):
        row: Dict[str, Any] = {"design": index, **design, "case": name}
        if isinstance(got, str):
            row["error"] = got
            rows.append(row)
            continue
        row.update(got if names is None else {k: v for k, v in got.items() if k in names})
        row["error"] = None
        if funcs and name != _native.BENCH:
            try:
                if model is None:
                    model = _native.Model(_native.design_text(config_name, text, list(design.items())))
                model.reset()
                x = model.case_inputs(file, case_text)
                y = model.run(x)
                run = CaseRun(design, name, model, x, y)
                for f in funcs:
                    row.update(_custom(f, run))
            except Exception as e:
                row["error"] = f"{type(e).__name__}: {e}"
        rows.append(row)
    return rows


def _run_batch(batch: List[Tuple[int, int]], designs: Dict[int, Dict[str, Any]], payload, names, funcs) -> List[Dict[str, Any]]:
    """Runs one batch (on whichever worker the engine chose): its tasks grouped by design, in
    order."""
    rows: List[Dict[str, Any]] = []
    k = 0
    while k < len(batch):
        i = batch[k][0]
        js = []
        while k < len(batch) and batch[k][0] == i:
            js.append(batch[k][1])
            k += 1
        rows.extend(_run_design(payload, i, designs[i], js, names, funcs))
    return rows


def _batches(n_tasks: int, n_cases: int, workers: int, batch_size: Optional[int]) -> List[Tuple[int, int]]:
    """Contiguous task ranges. By default four batches a worker (the engine balances them)
    and never fewer tasks in one than a design's cases, so each design's model is built
    once."""
    if batch_size is None:
        batch_size = max(n_cases, math.ceil(n_tasks / max(1, 4 * workers)))
    if batch_size < 1:
        raise ValueError(f"batch_size={batch_size}: at least 1")
    return [(a, min(a + batch_size, n_tasks)) for a in range(0, n_tasks, batch_size)]


def _local(jobs, payload, names, funcs, workers):
    from concurrent.futures import ThreadPoolExecutor

    # The Rust work runs with the interpreter's lock released: threads run it in parallel.
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(_run_batch, b, d, payload, names, funcs) for b, d in jobs]
        return [_result(f.result) for f in futs]


def _result(get):
    try:
        return get()
    except Exception as e:  # the engine lost the batch (a worker died): its rows say so
        return e


def _ray(jobs, payload, names, funcs, workers):
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    ref = ray.put(payload)
    task = ray.remote(num_cpus=1, max_retries=0)(_run_batch)
    futs = [task.remote(b, d, ref, names, funcs) for b, d in jobs]
    return [_result(lambda f=f: ray.get(f)) for f in futs]


def _dask(jobs, payload, names, funcs, workers, client=None):
    from distributed import Client, LocalCluster

    own = None
    if client is None:
        try:
            from distributed import get_client

            client = get_client()
        except ValueError:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = own = Client(cluster)
    try:
        # A key of its own (not the data's hash): a study run again with the same payload
        # must not share a key the last one's release is still dropping ("lost dependencies").
        ref = client.scatter(payload, broadcast=True, hash=False)
        futs = [client.submit(_run_batch, b, d, ref, names, funcs, pure=False) for b, d in jobs]
        return [_result(f.result) for f in futs]
    finally:
        if own is not None:
            cluster = own.cluster
            own.close()
            cluster.close()


def _workers(engine: str, workers: Optional[int], client) -> int:
    if workers is not None:
        return workers
    if engine == "ray":
        import ray

        if ray.is_initialized():
            return max(1, int(ray.cluster_resources().get("CPU", 1)))
    if engine == "dask" and client is not None:
        return max(1, sum(client.nthreads().values()))
    return os.cpu_count() or 1


def study(
    designs: Sequence[Dict[str, Any]],
    cases: Sequence[Union[str, "os.PathLike[str]"]],
    *,
    config: Union[str, "os.PathLike[str]"],
    metrics: Optional[Sequence[Metric]] = None,
    engine: str = "local",
    workers: Optional[int] = None,
    batch_size: Optional[int] = None,
    client: Any = None,
) -> pd.DataFrame:
    """Runs every design over every case and returns one row per task.

    ``designs``: dicts of config key paths (as ``leafhil fit`` names them, wildcards allowed:
    ``"spring.*.leaves[*].thickness_mm"``) and values (float, int, bool, str), each written
    over ``config``. ``cases``: load cases (``.toml``), CSV traces (``.csv``), or ``"bench"``
    for the virtual bench's rates and stresses. Each case is played straight into the model
    (no bus), from the model as built.

    ``metrics``: ``None`` for all of leafhil's (:data:`leafhil.CASE_METRICS`,
    :data:`leafhil.BENCH_METRICS`), or a list of their names and of functions of a
    :class:`CaseRun` returning a number (named after the function) or a dict of them.

    ``engine``: ``"local"`` (this process's threads), ``"ray"`` (the cluster ``ray.init``
    connected to; a local one of ``workers`` CPUs if none), ``"dask"`` (``client``, else the
    current ``distributed`` client, else a ``LocalCluster`` of ``workers`` processes for the
    call). ``batch_size``: tasks per engine task (default: four batches a worker).

    Columns: ``design`` (its index), each design key, ``case``, the metrics, ``error`` (None,
    or why the task failed: a design the model refuses, a case that cannot be played, a worker
    lost). Rows are in design-major order, identical on every engine.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}: one of {', '.join(ENGINES)}")
    designs = [dict(d) for d in designs]
    for i, d in enumerate(designs):
        for k in d:
            if not isinstance(k, str):
                raise TypeError(f"designs[{i}]: key {k!r} is not a str (a config key path)")
    config_name, text = _native.config_text(config)
    case_list = [_case(c) for c in cases]
    if not designs or not case_list:
        return pd.DataFrame(columns=["design", "case", "error"])
    names, funcs = _split_metrics(metrics)
    n_tasks = len(designs) * len(case_list)
    nw = _workers(engine, workers, client)
    payload = (config_name, text, case_list)
    jobs = []
    for a, b in _batches(n_tasks, len(case_list), nw, batch_size):
        batch = [divmod(t, len(case_list)) for t in range(a, b)]
        jobs.append((batch, {i: designs[i] for i in {t[0] for t in batch}}))
    if engine == "local":
        results = _local(jobs, payload, names, funcs, nw)
    elif engine == "ray":
        results = _ray(jobs, payload, names, funcs, nw)
    else:
        results = _dask(jobs, payload, names, funcs, nw, client)
    rows: List[Dict[str, Any]] = []
    for (batch, ds), got in zip(jobs, results):
        if isinstance(got, Exception):
            why = f"the engine lost this task's batch: {type(got).__name__}: {got}"
            rows.extend({"design": i, **ds[i], "case": case_list[j][0], "error": why} for i, j in batch)
        else:
            rows.extend(got)
    df = pd.DataFrame(rows)
    front = ["design", *dict.fromkeys(k for d in designs for k in d), "case"]
    rest = [c for c in df.columns if c not in front and c != "error"]
    return df[front + rest + ["error"]]
