"""The measurements of tools/py-bench (run by it, in its environment)."""

import json
import math
import os
import statistics
import subprocess
import sys
import time

import numpy as np

import leafhil

RUST = sys.argv[1]
CONFIG = "config/rig_spring.toml"
CASE = "config/loadcases/K1.toml"
N = 100_000
ROUNDS = int(os.environ.get("ROUNDS", "9"))
REPEATS = int(os.environ.get("REPEATS", "3"))
CPU = int(os.environ.get("CPU", str(os.cpu_count() - 1)))


def rust_ns():
    out = subprocess.run(
        ["taskset", "-c", str(CPU), RUST, CONFIG, CASE, str(N), "5"],
        check=True, capture_output=True, text=True,
    )
    return float(out.stdout)


def python_ns(m, x, out=None):
    times = []
    for _ in range(5):
        m.reset()
        t = time.perf_counter()
        m.run(x, out=out)
        times.append((time.perf_counter() - t) * 1e9 / len(x))
    return statistics.median(times)


def throughput():
    m = leafhil.Model(CONFIG)
    rows = m.case_inputs(CASE)
    x = np.ascontiguousarray(np.tile(rows, (math.ceil(N / len(rows)), 1))[:N])
    out = np.empty((N, len(m.output_names)))
    all_cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {CPU})
    pairs = []
    try:
        for _ in range(ROUNDS):
            r, p, q = rust_ns(), python_ns(m, x), python_ns(m, x, out)
            pairs.append((r, p, q))
    finally:
        os.sched_setaffinity(0, all_cpus)
    res = {"n": N, "rust_ns_per_step": statistics.median(r for r, _, _ in pairs)}
    for key, i, what in (("fresh", 1, "a new output array each call"), ("out", 2, "out= an array of the caller's")):
        ratios = sorted(r[0] / r[i] for r in pairs)
        ns = statistics.median(r[i] for r in pairs)
        res[key] = {"python_ns_per_step": ns, "ratio_median": statistics.median(ratios), "ratio_range": [ratios[0], ratios[-1]]}
        print(
            f"Model.run, n = {N}, {what}: {ns:.0f} ns a step against the Rust loop's "
            f"{res['rust_ns_per_step']:.0f}: throughput {statistics.median(ratios):.3f}× "
            f"({ratios[0]:.3f}–{ratios[-1]:.3f}, {ROUNDS} pairs)"
        )
    return res


def designs():
    return [
        {"spring.*.leaves[*].thickness_mm": t, "friction.coulomb_n": c}
        for t in np.linspace(12.0, 16.0, 25)
        for c in np.linspace(1000.0, 4000.0, 20)
    ]


CASES = ["config/loadcases/K1.toml", "config/loadcases/K5.toml"]


def timed(f):
    ts = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        df = f()
        ts.append(time.perf_counter() - t)
        assert df.error.isna().all(), df.error.dropna().iloc[0]
    return statistics.median(ts), df


def on_ray(workers, **kw):
    import ray

    t = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    start = time.perf_counter() - t
    try:
        s, df = timed(lambda: leafhil.study(designs(), CASES, config=CONFIG, engine="ray", **kw))
    finally:
        ray.shutdown()
    return s, start, df


def on_dask(workers, **kw):
    from distributed import Client, LocalCluster

    t = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    start = time.perf_counter() - t
    try:
        s, df = timed(lambda: leafhil.study(designs(), CASES, config=CONFIG, engine="dask", client=client, **kw))
    finally:
        client.close()
        cluster.close()
    return s, start, df


def scaling():
    n = len(designs()) * len(CASES)
    local1, ref = timed(lambda: leafhil.study(designs(), CASES, config=CONFIG, engine="local", workers=1))
    print(f"study of {n} tasks: local, one thread: {local1:.2f} s ({local1 / n * 1e3:.2f} ms a task)")
    res = {"tasks": n, "local_1_s": local1, "work_ms_per_task": local1 / n * 1e3}
    for name, run in (("ray", on_ray), ("dask", on_dask)):
        one, start1, df1 = run(1)
        two, start2, df2 = run(2)
        each, _, _ = run(1, batch_size=1)
        assert df1.equals(ref) and df2.equals(ref), f"{name}: not the local DataFrame"
        over = (each - one) / n * 1e3
        res[name] = {
            "one_worker_s": one,
            "two_workers_s": two,
            "scaling": one / two,
            "start_s": [start1, start2],
            "overhead_ms_per_engine_task": over,
            "overhead_share_batched": (one - local1) / local1,
        }
        print(
            f"  {name}: 1 worker {one:.2f} s, 2 workers {two:.2f} s: {one / two:.2f}×; "
            f"{over:.2f} ms overhead an engine task (a task a batch: {each:.2f} s); batched, the "
            f"engine adds {(one - local1) / local1 * 100:+.1f} % to one thread's time; "
            f"cluster start {start1:.1f} s"
        )
    return res


if __name__ == "__main__":
    part = os.environ.get("PART", "all")
    out = {}
    if part in ("all", "throughput"):
        out["throughput"] = throughput()
    if part in ("all", "study"):
        out["study"] = scaling()
    path = os.path.join(os.environ.get("CARGO_TARGET_DIR", "target"), "py-bench.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    print(f"figures in {path}")
