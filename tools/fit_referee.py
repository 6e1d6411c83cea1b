#!/usr/bin/env python3
"""An outside optimizer as the referee of `leafhil fit`: scipy.optimize.least_squares (bounded
'trf', someone else's code) over leafhil's FMU stepped by fmpy (someone else's importer), on the
same measured runs, free keys, bounds and residuals, must reach the same optimum as leafhil's own
Levenberg-Marquardt: parameters within 1 %, cost within 0.1 %.

  tools/fit_referee.py LEAFHIL WORKDIR     (pip install scipy numpy fmpy)

The data: a "truth" spring (config/rig_spring.toml with other friction) replayed through the
whole stack (`leafhil replay K1 K5 --record`), its vertical force measured with seeded Gaussian
noise (40 N) — written as CSV traces both fits read. Each scipy evaluation writes the config at
its point, packs it as an FMU (`leafhil fmu`) and steps it with fmpy through every run, exactly
as the fit's objective does (a fresh instance a run, one step a row). Residuals as leafhil
defines them: (model − measured) / (the target's measured range over every run). Prints one
JSON line; exits non-zero with a message when the two disagree.
"""
import json
import os
import re
import subprocess
import sys

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fmu_check import open_fmu, setter, start, vars_of  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FREE = [
    ("friction.coulomb_n", "coulomb_n", 500.0, 6000.0),
    ("friction.beta_c_loading_mm", "beta_c_loading_mm", 0.3, 5.0),
    ("friction.beta_c_unloading_mm", "beta_c_unloading_mm", 0.3, 5.0),
]
TRUTH = [3000.0, 2.0, 1.0]
CASES = ["K1", "K5"]
INPUTS = {"z.mode": "", "brake.mode": "", "y.mode": "", "z.z_mm": "mm", "brake.fx_n": "N", "y.fy_n": "N"}
TARGET = "z.fz_n"


def config_at(start_text, x):
    """The start config with each free key set to x (the keys of [friction])."""
    text = start_text
    for (_, key, _, _), v in zip(FREE, x):
        text, n = re.subn(rf"^{key} = [0-9.eE+-]+", f"{key} = {float(v)!r}", text, flags=re.M)
        if n != 1:
            sys.exit(f"{key}: {n} places in the start config")
    return text


def measure(leafhil, work):
    """Replays the truth and writes each case's measured CSV; returns the paths."""
    start_text = open(os.path.join(ROOT, "config/rig_spring.toml")).read()
    truth = config_at(start_text, TRUTH)
    with open(os.path.join(work, "truth.toml"), "w") as f:
        f.write(truth)
    hil = open(os.path.join(ROOT, "config/hil.toml")).read()
    hil = hil.replace('model = "rig_spring.toml"', f'model = "{work}/truth.toml"')
    hil = hil.replace('dbc = "../dbc/leafhil.dbc"', f'dbc = "{ROOT}/dbc/leafhil.dbc"')
    with open(os.path.join(work, "hil.toml"), "w") as f:
        f.write(hil)
    cases = [os.path.join(ROOT, f"config/loadcases/{c}.toml") for c in CASES]
    subprocess.run(
        [leafhil, "replay", *cases, "--config", f"{work}/hil.toml", "--record", f"{work}/rec", "--quiet"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    rng = np.random.RandomState(1)
    paths = []
    for c in CASES:
        with open(f"{work}/rec/{c}/loop.csv") as f:
            header = f.readline().strip().split(",")
            rows = np.array([[float(x) for x in l.split(",")] for l in f])
        col = {h: rows[:, i] for i, h in enumerate(header)}
        fz = col["out:" + TARGET] + rng.normal(0.0, 40.0, len(rows))
        p = f"{work}/{c}.csv"
        with open(p, "w") as f:
            heads = ["time [s]"] + [f"{n} [{u}]" for n, u in INPUTS.items()]
            f.write(",".join(heads + [f"{TARGET} [N]"]) + "\n")
            for k in range(len(rows)):
                vals = [repr(k * 0.001)] + [repr(float(col["in:" + n][k])) for n in INPUTS] + [repr(float(fz[k]))]
                f.write(",".join(vals) + "\n")
        paths.append(p)
    return start_text, paths


def read_csv(p):
    with open(p) as f:
        names = [h.rsplit(" [", 1)[0] for h in f.readline().strip().split(",")]
        rows = np.array([[float(x) for x in l.split(",")] for l in f])
    return {n: rows[:, i] for i, n in enumerate(names)}


class FmuObjective:
    def __init__(self, leafhil, work, start_text, paths):
        self.leafhil, self.work, self.start_text = leafhil, work, start_text
        self.runs = [read_csv(p) for p in paths]
        allv = np.concatenate([r[TARGET] for r in self.runs])
        self.scale = allv.max() - allv.min()
        self.evaluations = 0

    def __call__(self, x):
        self.evaluations += 1
        cfg = f"{self.work}/at.toml"
        with open(cfg, "w") as f:
            f.write(config_at(self.start_text, x))
        fmu_path = f"{self.work}/at.fmu"
        subprocess.run([self.leafhil, "fmu", cfg, "-o", fmu_path], check=True, stdout=subprocess.DEVNULL)
        res = []
        for run in self.runs:
            md, fmu = open_fmu(fmu_path)
            by = vars_of(md)
            set_, get = setter(md, fmu)
            dt = float(md.defaultExperiment.stepSize)
            start(md, fmu)
            ins = [(by["in:" + n], run[n]) for n in INPUTS]
            vr = [by["out:" + TARGET].valueReference]
            out = np.empty(len(run["time"]))
            for k in range(len(out)):
                for v, col in ins:
                    set_(v, col[k])
                fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
                out[k] = get(vr)[0]
            fmu.terminate()
            fmu.freeInstance()
            res.append((out - run[TARGET]) / self.scale)
        return np.concatenate(res)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    leafhil, work = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    os.makedirs(work, exist_ok=True)
    start_text, paths = measure(leafhil, work)
    with open(f"{work}/start.toml", "w") as f:
        f.write(start_text)
    args = [leafhil, "fit", *paths, "--config", f"{work}/start.toml", "-o", f"{work}/fitted.toml", "--json"]
    for key, _, lo, hi in FREE:
        args += ["--free", f"{key}={lo}..{hi}"]
    ours = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)
    x_ours = np.array(ours["x"])

    obj = FmuObjective(leafhil, work, start_text, paths)
    # The same objective at leafhil's optimum, through the FMU: the residuals agree.
    cost_ours_fmu = 0.5 * float(np.sum(obj(x_ours) ** 2))
    x0 = np.array([float(re.search(rf"^{key} = ([0-9.eE+-]+)", start_text, re.M).group(1)) for _, key, _, _ in FREE])
    lo = np.array([f[2] for f in FREE])
    hi = np.array([f[3] for f in FREE])
    sol = least_squares(
        obj, x0, bounds=(lo, hi), method="trf", x_scale="jac", diff_step=1e-4,
        ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=200,
    )
    rel_x = np.abs(sol.x - x_ours) / np.abs(x_ours)
    rel_cost = abs(sol.cost - ours["cost"]) / ours["cost"]
    report = {
        "leafhil": {"x": x_ours.tolist(), "cost": ours["cost"], "evaluations": ours["evaluations"]},
        "scipy": {"x": sol.x.tolist(), "cost": float(sol.cost), "evaluations": obj.evaluations - 1,
                  "status": int(sol.status)},
        "cost_of_leafhil_x_through_fmu": cost_ours_fmu,
        "max_rel_x": float(rel_x.max()),
        "rel_cost": rel_cost,
    }
    print(json.dumps(report))
    if abs(cost_ours_fmu - ours["cost"]) > 1e-9 * ours["cost"]:
        sys.exit(f"the FMU's cost at leafhil's optimum {cost_ours_fmu} is not leafhil's {ours['cost']}")
    if rel_x.max() > 0.01:
        sys.exit(f"parameters differ by {rel_x.max():.3%} (more than 1 %)")
    if rel_cost > 0.001:
        sys.exit(f"costs differ by {rel_cost:.4%} (more than 0.1 %)")


if __name__ == "__main__":
    main()
