"""Seed 000's question for one spring: which leaf thickness and clamp length give the rate you
want? A thickness × clamp-length grid of the rig spring on the virtual bench, as a study, and
its vertical rate drawn as a map with the design point marked.

    python examples/python/rate_map.py [--engine local|ray|dask] [--out rate_map.png] [--n 12]

Run from the repository's root (the config is there); needs matplotlib for the picture.
"""

import argparse

import numpy as np

import leafhil


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engine", default="local", choices=leafhil.study.__globals__["ENGINES"])
    ap.add_argument("--out", default="rate_map.png")
    ap.add_argument("--n", type=int, default=12, help="grid points along each axis")
    a = ap.parse_args()

    thickness = np.linspace(12.0, 17.0, a.n)  # mm, every leaf of both halves
    clamp = np.linspace(120.0, 240.0, a.n)  # mm, the U-bolt seat
    designs = [
        {"spring.*.leaves[*].thickness_mm": float(t), "spring.clamp_length_mm": float(c)}
        for t in thickness
        for c in clamp
    ]
    df = leafhil.study(
        designs,
        ["bench"],
        config="config/rig_spring.toml",
        metrics=["bench.vertical_rate_n_per_m", "bench.main_leaf_stress_mpa"],
        engine=a.engine,
    )
    failed = df[df.error.notna()]
    for _, r in failed.iterrows():
        print(f"design {r.design}: {r.error}")
    rate = (
        df.pivot(index="spring.*.leaves[*].thickness_mm", columns="spring.clamp_length_mm",
                 values="bench.vertical_rate_n_per_m")
        / 1e3
    )
    print(f"{len(df)} designs, {len(failed)} refused; vertical rate [N/mm]:")
    print(rate.round(0).to_string())

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    cs = ax.contourf(rate.columns, rate.index, rate.values, levels=14, cmap="viridis")
    lines = ax.contour(rate.columns, rate.index, rate.values, levels=[300, 400, 480, 600, 800],
                       colors="white", linewidths=0.8)
    ax.clabel(lines, fmt="%d N/mm", fontsize=8)
    ax.plot([180], [15], "r*", markersize=12, label="config/rig_spring.toml")
    ax.set_xlabel("clamp length [mm]")
    ax.set_ylabel("leaf thickness [mm] (all twelve leaves)")
    ax.set_title("Vertical rate of the rig spring, leafhil's virtual bench")
    fig.colorbar(cs, label="vertical rate [N/mm]")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
