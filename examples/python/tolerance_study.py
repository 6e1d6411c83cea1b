"""A Monte Carlo over manufacturing tolerances: each leaf's thickness drawn about its nominal
15 mm (σ 0.1 mm, leaf by leaf), the Coulomb friction ±15 % (σ), each spring played through
the load case K1; the histogram of the peak leaf stress over the population, with its mean
and its 99th percentile.

    python examples/python/tolerance_study.py [--engine local|ray|dask] [--n 400] [--out tolerance.png]

With ``--engine ray`` it runs on the cluster ``ray.init`` reaches (RAY_ADDRESS), or a local
one; with ``dask``, a LocalCluster for the call. Needs matplotlib for the picture.
"""

import argparse

import numpy as np

import leafhil

LEAVES = 6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engine", default="local", choices=["local", "ray", "dask"])
    ap.add_argument("--n", type=int, default=400, help="springs in the population")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default="tolerance.png")
    a = ap.parse_args()

    rng = np.random.default_rng(a.seed)
    designs = []
    for _ in range(a.n):
        d = {
            f"spring.{half}.leaves[{k}].thickness_mm": float(rng.normal(15.0, 0.1))
            for half in ("front", "rear")
            for k in range(LEAVES)
        }
        d["friction.coulomb_n"] = float(2500.0 * (1.0 + 0.15 * rng.standard_normal()))
        designs.append(d)
    df = leafhil.study(
        designs,
        ["config/loadcases/K1.toml"],
        config="config/rig_spring.toml",
        metrics=["peak_leaf_stress_mpa", "fz_max_n", "hysteresis_j"],
        engine=a.engine,
    )
    ok = df[df.error.isna()]
    s = ok.peak_leaf_stress_mpa
    print(
        f"{len(ok)} of {len(df)} springs ran; peak leaf stress over K1: mean {s.mean():.1f} MPa, "
        f"σ {s.std():.1f}, 99th percentile {s.quantile(0.99):.1f}, max {s.max():.1f}"
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.hist(s, bins=30, color="#4a7ab0", edgecolor="white")
    for v, name in ((s.mean(), "mean"), (s.quantile(0.99), "99th percentile")):
        ax.axvline(v, color="k", linestyle="--" if name == "mean" else ":", linewidth=1)
        ax.text(v, ax.get_ylim()[1] * 0.95, f" {name}\n {v:.0f} MPa", va="top", fontsize=8)
    ax.set_xlabel("peak leaf stress over K1 [MPa]")
    ax.set_ylabel("springs")
    ax.set_title(f"Tolerance study: {len(ok)} rig springs (thickness σ 0.1 mm, friction σ 15 %)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
