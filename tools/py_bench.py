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


def _list(designs):
    return designs() if callable(designs) else designs


def timed(f):
    ts = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        df = f()
        ts.append(time.perf_counter() - t)
        assert df.error.isna().all(), df.error.dropna().iloc[0]
    return statistics.median(ts), df


def on_ray(workers, designs=designs, cases=CASES, **kw):
    import ray

    t = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    start = time.perf_counter() - t
    try:
        s, df = timed(lambda: leafhil.study(_list(designs), cases, config=CONFIG, engine="ray", **kw))
    finally:
        ray.shutdown()
    return s, start, df


def on_dask(workers, designs=designs, cases=CASES, **kw):
    from distributed import Client, LocalCluster

    t = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    start = time.perf_counter() - t
    try:
        s, df = timed(
            lambda: leafhil.study(_list(designs), cases, config=CONFIG, engine="dask", client=client, **kw)
        )
    finally:
        client.close()
        cluster.close()
    return s, start, df


def scaling():
    n = len(designs()) * len(CASES)
    local1, ref = timed(lambda: leafhil.study(designs(), CASES, config=CONFIG, engine="local", workers=1))
    print(f"study of {n} tasks: local, one thread: {local1:.2f} s ({local1 / n * 1e3:.2f} ms a task)")
    res = {"tasks": n, "local_1_s": local1, "work_ms_per_task": local1 / n * 1e3}
    # The engines' own cost a task: 1 000 designs of one case each, so a task is the same
    # work (its model built, K1 played) however the tasks are batched.
    single = [{"friction.coulomb_n": c} for c in np.linspace(1000.0, 4000.0, n)]
    k1 = CASES[:1]
    local_single, _ = timed(lambda: leafhil.study(single, k1, config=CONFIG, engine="local", workers=1))
    res["work_ms_per_single_task"] = local_single / n * 1e3
    for name, run in (("ray", on_ray), ("dask", on_dask)):
        one, start1, df1 = run(1)
        two, start2, df2 = run(2)
        assert df1.equals(ref) and df2.equals(ref), f"{name}: not the local DataFrame"
        each, _, _ = run(1, designs=single, cases=k1, batch_size=1)
        batched, _, _ = run(1, designs=single, cases=k1)
        over = (each - batched) / n * 1e3
        res[name] = {
            "one_worker_s": one,
            "two_workers_s": two,
            "scaling": one / two,
            "start_s": [start1, start2],
            "overhead_ms_per_engine_task": over,
            "one_task_a_batch_s": each,
            "batched_s": batched,
            "one_worker_over_local_thread": one / local1,
        }
        print(
            f"  {name}: 1 worker {one:.2f} s, 2 workers {two:.2f} s: {one / two:.2f}×; "
            f"{over:.2f} ms an engine task ({n} one-case designs, one a batch {each:.2f} s, "
            f"batched {batched:.2f} s; a task's work {local_single / n * 1e3:.2f} ms); "
            f"one worker takes {one / local1:.2f}× one local thread's time; cluster start "
            f"{start1:.1f} s"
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
