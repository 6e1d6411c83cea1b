#!/usr/bin/env python3
"""A solid model as the referee of the massless spring: CalculiX (ccx, someone else's solver)
on a 3-D mesh of the same spring, leaf by leaf.

  tools/solid_referee.py CONFIG [--dx MM] [--nt N] [--nw N] [--interface clipped|sliding|contact]
                         [--friction MU] [--json] [--check [--open RATE,...]] [--convergence]
                         [--keep DIR] [--leafhil BIN]      (needs ccx: apt-get install calculix-ccx)

What it builds, from what `leafhil bench CONFIG --json` says the spring is made of (its
`construction` and `leaves`, so a stiffness-based spring's derived leaves are the ones meshed):

- each leaf of each half its own solid of 8-node hexahedra with incompatible modes (C3D8I):
  its length, width and thickness along the half, NT elements through the thickness, NW across
  the width, DX mm along it. The main leaf is on top, its mid-plane the massless model's beam
  axis. Leaves of one thickness lie face on face; tapered leaves (a profile, a parabolic
  spring) are flat, touching at the clamp and through a 40 mm liner at each lower leaf's tip;
- between neighbouring leaves (--interface):
  `clipped` (the default) — pressed together (the design load keeps every interface closed)
  and free to slide along the leaf, held side to side along the centre line as rebound clips
  and the centre bolt hold a stack; `sliding` — the same without the side hold;
  `contact` — face-to-face penalty contact, frictionless or with --friction MU: unilateral,
  the leaves free to part (a variant: ccx takes tens of contact iterations a step and it is
  not yet trusted, see docs/model.md);
- the clamp rigid, as the massless model has it: every leaf's section at the clamp edge moves
  with the seat (a rigid body whose reference is the brake lever's point, h_b below the seat
  centre);
- each eye a rigid end of the main leaf with its pin at the eye radius above the beam axis,
  the bushing's radial, axial and conical rates as springs (rigid and free as the massless
  model has them when the config has no bushing), the rotation about the pin free; a shackle
  frees the pin along x and adds the link's pendulum rate under the design load, -F/l for a
  hanging link (the same first-order term the massless model carries: kinematics, not the
  elasticity under test).

The bench, with the boundary conditions of `leafhil bench`: first the design load on the seat
(roll and yaw held, brake, lateral and wind-up free); then each rate as a perturbation of 2 %
of the load (2 mrad for roll) about it, from the seat's reaction and displacement: vertical
(the same conditions), torsional (roll driven, z held, brake, lateral, wind-up free), wind-up
(z and roll held, brake and lateral free), lateral (z and roll held, brake and wind-up free),
longitudinal (the brake lever's point driven along x, z and roll held, lateral and wind-up
free). The geometry is linear (small displacements: the massless model's rates are at the
flat design position). Each leaf's bending stress is the linear part of σ_xx through its
thickness (what a pair of strain gauges reads, free of the clamp edge's singular corner), its
peak over the leaf, extrapolated to the clamp edge.

Prints the rates and each leaf's peak stress, solid against massless, and their relative
difference; --check exits non-zero if one exceeds the issue's bounds (vertical and wind-up 3 %,
lateral and torsional 10 %, a leaf's stress 10 %); --convergence prints the table over a
sequence of meshes.
"""
import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BOUNDS = {"vertical": 0.03, "windup": 0.03, "lateral": 0.10, "torsional": 0.10}
STRESS_BOUND = 0.10
# The tip liner between tapered leaves: its length along the leaf [mm], unless the bench says.
LINER_MM = 40.0
RATES = [
    # name, bench key, unit scale from the deck's (N, mm) to the bench's SI
    ("vertical", "vertical_rate_n_per_m", 1e3),
    ("torsional", "torsional_rate_nm_per_rad", 1e-3),
    ("windup", "windup_rate_nm_per_rad", 1e-3),
    ("lateral", "lateral_rate_n_per_m", 1e3),
    ("longitudinal", "longitudinal_rate_n_per_m", 1e3),
]


def fail(msg):
    print(f"solid_referee: {msg}", file=sys.stderr)
    sys.exit(2)


def bench(leafhil, config):
    out = subprocess.run([leafhil, "bench", config, "--json"], capture_output=True, text=True)
    if out.returncode != 0:
        fail(f"leafhil bench {config}: {out.stderr.strip()}")
    return json.loads(out.stdout)


def interp(profile, x):
    """Width and thickness [mm] of a leaf at |x| from its profile [[x, w, h], ...]."""
    x = abs(x)
    if x <= profile[0][0]:
        return profile[0][1], profile[0][2]
    for (x0, w0, h0), (x1, w1, h1) in zip(profile, profile[1:]):
        if x <= x1:
            f = 0.0 if x1 == x0 else (x - x0) / (x1 - x0)
            return w0 + f * (w1 - w0), h0 + f * (h1 - h0)
    return profile[-1][1], profile[-1][2]


def stations(a, b, points, dx):
    """Node positions along x over [a, b] through every point in `points`, spaced ≤ dx."""
    keys = sorted({round(p, 6) for p in points if a - 1e-9 <= p <= b + 1e-9} | {a, b})
    keys = [k for i, k in enumerate(keys) if i == 0 or k - keys[i - 1] > 1e-3]
    xs = [keys[0]]
    for x0, x1 in zip(keys, keys[1:]):
        n = max(1, math.ceil((x1 - x0) / dx - 1e-9))
        xs.extend(x0 + (x1 - x0) * k / n for k in range(1, n + 1))
    return xs


class Mesh:
    """Nodes and C3D8I elements of every leaf, with the sets the deck needs."""

    def __init__(self):
        self.nodes = []  # (x, y, z)
        self.elems = []  # (8 node ids)
        self.sets = {}
        self.surfaces = {}
        # per leaf of a half: (half, leaf number, the bench's leaf, [(x, h, [(elem, layer)])])
        self.leaf_elems = []
        self.faces = {}  # (half, leaf, "top" | "bottom"): {(station, iw): node}
        self.stations = {}  # (half, leaf): x of each station [mm]
        self.liners = False
        self.liner = LINER_MM

    def node(self, x, y, z):
        self.nodes.append((x, y, z))
        return len(self.nodes)

    def add_set(self, name, ids):
        self.sets.setdefault(name, []).extend(ids)


def mesh_spring(rep, dx, nt, nw):
    """The leaves of both halves below the main leaf's mid-plane (z = 0 the beam axis), the
    clamp region left out of the mesh but its edge's nodes kept (they move with the seat)."""
    c = rep["construction"]
    if nw % 2:
        fail(f"--nw {nw}: the width needs an even number of elements (a centre line)")
    m = Mesh()
    m.nw = nw
    for sign, hname in ((1.0, "front"), (-1.0, "rear")):
        half = c[hname]
        leaves = sorted((l for l in rep["leaves"] if l["half"] == hname), key=lambda l: l["leaf"])
        clamp, length = half["clamp_mm"], half["length_mm"]
        # Shared stations, so neighbouring leaves' faces meet node on node.
        points = [clamp, length] + [l["length_mm"] for l in leaves]
        xs_all = stations(clamp, length, points, dx)
        # Leaves of one thickness lie face on face. Tapered leaves (a profile or a parabolic
        # spring) are flat leaves that touch at the clamp and, through a liner, at their tips:
        # nested face on face they would be arched, which no tapered stack is.
        tapered = any(
            max(p[2] for p in l["profile_mm"]) - min(p[2] for p in l["profile_mm"]) > 1e-6
            for l in leaves
        )
        m.liners = tapered
        # The massless model's own liner where it has one (a tied stack), else the default.
        m.liner = c.get("tip_liner_mm") or LINER_MM
        hc = [interp(l["profile_mm"], clamp)[1] for l in leaves]

        def top(k, x):
            if tapered:
                mid = hc[0] / 2 - sum(hc[:k]) - hc[k] / 2
                return mid + interp(leaves[k]["profile_mm"], x)[1] / 2
            t = interp(leaves[0]["profile_mm"], x)[1] / 2.0
            for j in range(k):
                t -= interp(leaves[j]["profile_mm"], min(x, leaves[j]["length_mm"]))[1]
            return t

        for k, l in enumerate(leaves):
            xs = [x for x in xs_all if x <= l["length_mm"] + 1e-9]
            grid = {}
            for ix, x in enumerate(xs):
                w, h = interp(l["profile_mm"], x)
                zt = top(k, x)
                for it in range(nt + 1):
                    for iw in range(nw + 1):
                        grid[ix, it, iw] = m.node(
                            sign * x, -w / 2 + w * iw / nw, zt - h + h * it / nt
                        )
            name = f"{hname.upper()}{k + 1}"
            first = len(m.elems) + 1
            top_faces, bottom_faces, columns = [], [], []
            for ix in range(len(xs) - 1):
                col = []
                for it in range(nt):
                    for iw in range(nw):
                        # Nodes 1-4 the lower face counter-clockwise seen from above (x, then
                        # y increasing), 5-8 above: on the rear half x runs the other way.
                        a, b = (ix, ix + 1) if sign > 0 else (ix + 1, ix)
                        n = [
                            grid[a, it, iw], grid[b, it, iw], grid[b, it, iw + 1], grid[a, it, iw + 1],
                            grid[a, it + 1, iw], grid[b, it + 1, iw], grid[b, it + 1, iw + 1],
                            grid[a, it + 1, iw + 1],
                        ]
                        m.elems.append(n)
                        e = len(m.elems)
                        col.append((e, it))
                        if it == nt - 1:
                            top_faces.append(e)
                        if it == 0:
                            bottom_faces.append(e)
                xc = 0.5 * (xs[ix] + xs[ix + 1])
                columns.append((sign * xc, interp(l["profile_mm"], xc)[1], col))
            m.add_set(name, range(first, len(m.elems) + 1))
            m.surfaces[name + "TOP"] = [(e, "S2") for e in top_faces]
            m.surfaces[name + "BOT"] = [(e, "S1") for e in bottom_faces]
            m.leaf_elems.append((hname, k + 1, l, columns))
            m.stations[hname, k + 1] = xs
            m.faces[hname, k + 1, "top"] = {(ix, iw): grid[ix, nt, iw] for ix in range(len(xs))
                                            for iw in range(nw + 1)}
            m.faces[hname, k + 1, "bottom"] = {(ix, iw): grid[ix, 0, iw] for ix in range(len(xs))
                                               for iw in range(nw + 1)}
            m.add_set("NCLAMP", [grid[0, it, iw] for it in range(nt + 1) for iw in range(nw + 1)])
            if k == 0:
                last = len(xs) - 1
                m.add_set(
                    f"NEYE{hname.upper()}",
                    [grid[last, it, iw] for it in range(nt + 1) for iw in range(nw + 1)],
                )
    return m


def write_deck(path, rep, m, friction, design_load, interface):
    c = rep["construction"]
    e_mod, g_mod = c["youngs_modulus_mpa"], c["shear_modulus_mpa"]
    nu = e_mod / (2.0 * g_mod) - 1.0
    hb = c["brake_lever_mm"]
    lines = ["*HEADING", "leafhil solid referee", "*NODE, NSET=NLEAVES"]
    lines += [f"{i},{x:.9g},{y:.9g},{z:.9g}" for i, (x, y, z) in enumerate(m.nodes, 1)]
    extra = len(m.nodes)

    def new_node(x, y, z):
        nonlocal extra
        extra += 1
        lines.append(f"{extra},{x:.9g},{y:.9g},{z:.9g}")
        return extra

    lines.append("*NODE, NSET=NREF")
    seat = new_node(0.0, 0.0, -hb)
    seat_rot = new_node(0.0, 0.0, -hb)
    eyes = {}
    for sign, hname in ((1.0, "front"), (-1.0, "rear")):
        h = c[hname]
        ref = new_node(sign * h["length_mm"], 0.0, h["eye_radius_mm"])
        rot = new_node(sign * h["length_mm"], 0.0, h["eye_radius_mm"])
        pin = new_node(sign * h["length_mm"], 0.0, h["eye_radius_mm"])
        eyes[hname] = (ref, rot, pin)
    lines.append("*ELEMENT, TYPE=C3D8I, ELSET=LEAVES")
    lines += [f"{i}," + ",".join(map(str, n)) for i, n in enumerate(m.elems, 1)]
    for name, ids in m.sets.items():
        kind = "NSET" if name.startswith("N") else "ELSET"
        lines.append(f"*{kind}, {kind}={name}")
        ids = list(dict.fromkeys(ids))
        lines += [",".join(map(str, ids[i : i + 12])) for i in range(0, len(ids), 12)]
    lines += ["*MATERIAL, NAME=STEEL", "*ELASTIC", f"{e_mod:.9e},{nu:.9e}"]
    lines += ["*SOLID SECTION, ELSET=LEAVES, MATERIAL=STEEL"]
    lines += [f"*RIGID BODY, NSET=NCLAMP, REF NODE={seat}, ROT NODE={seat_rot}"]
    spring_no = len(m.elems)
    bc = []  # (node, dof) held at zero throughout

    def spring(kind, nodes, dofs, k):
        nonlocal spring_no
        spring_no += 1
        lines.append(f"*ELEMENT, TYPE={kind}, ELSET=SP{spring_no}")
        lines.append(f"{spring_no}," + ",".join(map(str, nodes)))
        lines.append(f"*SPRING, ELSET=SP{spring_no}")
        lines.append(",".join(map(str, dofs)))
        lines.append(f"{k:.9e}")

    # The preload's share on each eye: each eye takes the other half's length over the whole.
    lf, lr = c["front"]["length_mm"], c["rear"]["length_mm"]
    share = {"front": design_load * lr / (lf + lr), "rear": design_load * lf / (lf + lr)}
    for hname, (ref, rot, pin) in eyes.items():
        h = c[hname]
        lines.append(f"*RIGID BODY, NSET=NEYE{hname.upper()}, REF NODE={ref}, ROT NODE={rot}")
        radial, axial = h["eye_radial_n_per_mm"], h["eye_axial_n_per_mm"]
        twist, yaw = h["eye_twist_nm_per_rad"], h["eye_yaw_nm_per_rad"]
        shackle = h["end"] == "shackle"
        # x: the bushing's radial rate to the pin; the pin fixed, or on the shackle's swing.
        if radial is None:
            lines.append(f"*EQUATION\n2\n{ref},1,1.0,{pin},1,-1.0")
        else:
            spring("SPRING2", [ref, pin], [1, 1], radial)
        if shackle:
            sg = 1.0 if h["shackle_hanging"] else -1.0
            spring("SPRING1", [pin], [1], -sg * share[hname] / h["shackle_length_mm"])
        else:
            bc.append((pin, 1))
        bc += [(pin, 2), (pin, 3)]
        for dof, k in ((2, axial), (3, radial)):
            if k is None:
                bc.append((ref, dof))
            else:
                spring("SPRING1", [ref], [dof], k)
        if twist is None:
            bc.append((rot, 1))
        elif twist > 0:
            spring("SPRING1", [rot], [1], twist * 1e3)
        if yaw is not None and yaw > 0:
            spring("SPRING1", [rot], [3], yaw * 1e3)
    if interface in ("sliding", "clipped"):
        lines += sliding_ties(m, [3] if interface == "sliding" else [2, 3])
    else:
        lines += contact_pairs(m, friction, e_mod)
    lines.append("*BOUNDARY")
    lines += [f"{n},{d},{d},0.0" for n, d in bc]
    lines += [f"{seat_rot},1,1,0.0", f"{seat_rot},3,3,0.0"]
    steps, plan = bench_steps(seat, seat_rot, design_load)
    for k, step in enumerate(steps):
        lines += ["*STEP", "*STATIC, SOLVER=SPOOLES", "1.0,1.0"] + step
        lines += ["*NODE PRINT, NSET=NREF", "U,RF"]
        if k == 0:
            lines += ["*EL PRINT, ELSET=LEAVES", "S"]
        lines.append("*END STEP")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return seat, seat_rot, plan


def sliding_ties(m, dofs):
    """Neighbouring leaves kept together normal to their faces and free to slide along them
    (bilateral, frictionless): the massless model's own assumption, one curvature for the
    stack. The lower leaf's node follows the upper leaf's node above it; the clamp edge's
    nodes move with the seat already."""
    lines = []
    for (h, k, side), top in m.faces.items():
        if side != "top" or k == 1:
            continue
        above = m.faces[h, k - 1, "bottom"]
        xs, xs_above = m.stations[h, k], m.stations[h, k - 1]
        for (ix, iw), n in top.items():
            # Tapered leaves meet only through the liner at the lower leaf's tip; never where
            # the leaf above is the main leaf's end (that moves with the eye).
            if m.liners and (xs[ix] < xs[-1] - m.liner or (k == 2 and ix == len(xs_above) - 1)):
                continue
            if ix > 0 and (ix, iw) in above:
                for d in dofs:
                    # Laterally only along the centre line: the leaves held side to side
                    # without their Poisson contraction across the width tied together.
                    if d == 2 and 2 * iw != m.nw:
                        continue
                    gap = m.nodes[above[ix, iw] - 1][2] - m.nodes[n - 1][2]
                    if d == 2 and gap > 1e-9:
                        # Across a liner's gap the tie is a rigid link: the upper point moves
                        # as the lower one turned by the section's twist, -gap·θx, θx from the
                        # upper leaf's edges (so a rigid turn of the stack strains nothing; its
                        # z is free in every other equation).
                        a, b = above[ix, 0], above[ix, m.nw]
                        dy = m.nodes[b - 1][1] - m.nodes[a - 1][1]
                        lines += ["*EQUATION", "4",
                                  f"{above[ix, iw]},2,1.0,{n},2,-1.0,"
                                  f"{b},3,{gap / dy:.9e},{a},3,{-gap / dy:.9e}"]
                        continue
                    lines += ["*EQUATION", "2", f"{n},{d},1.0,{above[ix, iw]},{d},-1.0"]
    return lines


def contact_pairs(m, friction, e_mod):
    """Face-to-face penalty contact between neighbouring leaves of each half: the lower leaf's
    top is the slave."""
    lines = []
    for name, faces in m.surfaces.items():
        lines.append(f"*SURFACE, NAME={name}, TYPE=ELEMENT")
        lines += [f"{e},{f}" for e, f in faces]
    slope = 50.0 * e_mod / 10.0
    lines += ["*SURFACE INTERACTION, NAME=LEAFCONTACT",
              "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR", f"{slope:.6e}"]
    if friction:
        lines += ["*FRICTION", f"{friction},{slope / 10:.6g}"]
    pairs = sorted({(h, k) for (h, k, _, _) in m.leaf_elems})
    for h, k in pairs:
        if k > 1:
            lines.append("*CONTACT PAIR, INTERACTION=LEAFCONTACT, TYPE=SURFACE TO SURFACE")
            lines.append(f"{h.upper()}{k}TOP,{h.upper()}{k - 1}BOT")
    return lines


def bench_steps(seat, rot, load):
    """The steps: the design load, then each rate's ± perturbation about it. Loads and
    boundaries carry from step to step in ccx; `*CLOAD, OP=NEW` replaces every load."""
    df, dm, dth = 0.02 * load, 0.02 * load * 100.0, 0.002  # N; N·mm (2 % at 100 mm); rad
    loads = lambda *l: ["*CLOAD, OP=NEW"] + [f"{n},{d},{v:.9e}" for n, d, v in l]
    plan = [
        ("design", loads((seat, 3, load))),
        ("vertical+", loads((seat, 3, load + df))),
        ("vertical-", loads((seat, 3, load - df))),
        ("design2", loads((seat, 3, load))),
        # z held from here where the design load put it; roll and yaw stay held.
        ("torsional+", loads((seat, 1, 0.0)) + ["*BOUNDARY, FIXED", f"{seat},3,3",
                                               "*BOUNDARY", f"{rot},1,1,{dth}"]),
        ("torsional-", ["*BOUNDARY", f"{rot},1,1,{-dth}"]),
        ("windup+", loads((rot, 2, dm)) + ["*BOUNDARY", f"{rot},1,1,0.0"]),
        ("windup-", loads((rot, 2, -dm))),
        ("lateral+", loads((seat, 2, df))),
        ("lateral-", loads((seat, 2, -df))),
        ("longitudinal+", loads((seat, 1, df))),
        ("longitudinal-", loads((seat, 1, -df))),
    ]
    return [body for _, body in plan], {"names": [n for n, _ in plan], "df": df, "dm": dm,
                                        "dth": dth}


def run_ccx(workdir, job):
    env = dict(os.environ, OMP_NUM_THREADS=str(os.cpu_count() or 1))
    t0 = time.monotonic()
    out = subprocess.run(["ccx", "-i", job], cwd=workdir, capture_output=True, text=True, env=env)
    log = out.stdout + out.stderr
    with open(os.path.join(workdir, job + ".log"), "w") as f:
        f.write(log)
    if out.returncode != 0 or "*ERROR" in log:
        tail = "\n".join(l for l in log.splitlines() if "ERROR" in l or "error" in l)[-2000:]
        fail(f"ccx failed in {workdir} (see {job}.log):\n{tail or log[-2000:]}")
    return time.monotonic() - t0


def parse_dat(path):
    """The .dat's blocks in order: (kind, set, time, {id: values} or [(elem, ip, values)])."""
    blocks = []
    cur = None
    with open(path) as f:
        for line in f:
            s = line.strip()
            if not s:
                continue
            if " for set " in s and " and time " in s:
                kind = s.split("(")[0].strip()
                set_name = s.split(" for set ")[1].split()[0]
                t = float(s.rsplit("time", 1)[1])
                cur = (kind, set_name, t, [])
                blocks.append(cur)
                continue
            if cur is None:
                continue
            parts = s.split()
            try:
                vals = [float(p) for p in parts]
            except ValueError:
                cur = None
                continue
            cur[3].append(vals)
    return blocks


def node_values(blocks, kind, node):
    """Per step (in order), the values of `node` in the blocks of `kind`."""
    out = []
    for k, _set, _t, rows in blocks:
        if k == kind:
            row = next((r for r in rows if int(r[0]) == node), None)
            out.append(row[1:] if row else None)
    return out


def solid_rates(blocks, seat, rot, plan):
    u = node_values(blocks, "displacements", seat)
    th = node_values(blocks, "displacements", rot)
    mom = node_values(blocks, "forces", rot)
    at = {n: i for i, n in enumerate(plan["names"])}
    df, dm, dth = plan["df"], plan["dm"], plan["dth"]
    d = lambda series, name, comp: series[at[name + "+"]][comp] - series[at[name + "-"]][comp]
    return {
        "vertical": 2 * df / d(u, "vertical", 2),
        "torsional": d(mom, "torsional", 0) / (2 * dth),
        "windup": 2 * dm / d(th, "windup", 1),
        "lateral": 2 * df / d(u, "lateral", 1),
        "longitudinal": 2 * df / d(u, "longitudinal", 0),
    }


def gauss_levels(nodes, elem_nodes):
    """z of an 8-node element's lower and upper Gauss levels, and its x-centre."""
    zs = [nodes[n - 1][2] for n in elem_nodes]
    zl, zu = sum(zs[:4]) / 4, sum(zs[4:]) / 4
    g = 1 / math.sqrt(3)
    mid, half = (zl + zu) / 2, (zu - zl) / 2
    return mid - g * half, mid + g * half


def leaf_stresses(blocks, m):
    """Each leaf's peak linearised bending stress [MPa] and its place [mm]. ccx prints the
    eight Gauss points of a C3D8I with ξ fastest, then η, then ζ; per column of elements the
    stress is averaged over ξ and η at each ζ level and fitted linearly in z."""
    s_block = next(b for b in blocks if b[0] == "stresses")
    sxx = {}
    for row in s_block[3]:
        sxx.setdefault(int(row[0]), []).append(row[2])
    out = []
    for hname, k, leaf, columns in m.leaf_elems:
        bend = []
        for xc, h, col in columns:
            pts = []
            for e, _it in col:
                zl, zu = gauss_levels(m.nodes, m.elems[e - 1])
                v = sxx[e]
                pts.append((zl, sum(v[0:4]) / 4))
                pts.append((zu, sum(v[4:8]) / 4))
            # Average the width's points at each level, then the least-squares slope in z.
            n = len(pts)
            zm = sum(p[0] for p in pts) / n
            sm = sum(p[1] for p in pts) / n
            slope = sum((p[0] - zm) * (p[1] - sm) for p in pts) / sum(
                (p[0] - zm) ** 2 for p in pts
            )
            bend.append((xc, abs(slope) * h / 2))
        # The clamp edge: the first two columns' line, extrapolated.
        (x0, s0), (x1, s1) = bend[0], bend[1]
        edge = abs(leaf["profile_mm"][1][0]) * (1 if x0 > 0 else -1)
        s_edge = s0 + (s1 - s0) * (edge - x0) / (x1 - x0)
        peak = max(bend + [(edge, s_edge)], key=lambda p: p[1])
        out.append({"half": hname, "leaf": k, "solid_mpa": peak[1], "solid_at_mm": peak[0],
                    "massless_mpa": leaf["peak_stress_mpa"], "massless_at_mm": leaf["peak_at_mm"]})
    return out


def solve(rep, dx, nt, nw, friction, interface, keep=None):
    m = mesh_spring(rep, dx, nt, nw)
    work = keep or tempfile.mkdtemp(prefix="leafhil-solid.")
    os.makedirs(work, exist_ok=True)
    try:
        seat, rot, plan = write_deck(os.path.join(work, "spring.inp"), rep, m, friction,
                                     rep["design_load_n"], interface)
        secs = run_ccx(work, "spring")
        blocks = parse_dat(os.path.join(work, "spring.dat"))
        rates = solid_rates(blocks, seat, rot, plan)
        stresses = leaf_stresses(blocks, m)
    finally:
        if keep is None:
            shutil.rmtree(work, ignore_errors=True)
    return {"mesh": {"dx_mm": dx, "nt": nt, "nw": nw, "elements": len(m.elems),
                     "nodes": len(m.nodes)},
            "ccx_seconds": round(secs, 1), "rates": rates, "leaves": stresses}


def massless_rates(rep):
    return {name: rep[key] / scale for name, key, scale in RATES}


def compare(rep, sol):
    ml = massless_rates(rep)
    rows = []
    for name, _key, _scale in RATES:
        s, q = sol["rates"][name], ml[name]
        rows.append({"rate": name, "solid": s, "massless": q, "diff": q / s - 1,
                     "bound": BOUNDS.get(name)})
    return rows


def report(config, rep, sol, rows):
    units = {"vertical": ("N/mm", 1.0), "lateral": ("N/mm", 1.0), "longitudinal": ("N/mm", 1.0),
             "torsional": ("N·m/deg", 1e-3 * math.pi / 180), "windup": ("N·m/deg",
                                                                    1e-3 * math.pi / 180)}
    m = sol["mesh"]
    print(f"solid referee {config}: C3D8I, dx {m['dx_mm']} mm, {m['nt']} through the thickness, "
          f"{m['nw']} across, {m['elements']} elements; ccx {sol['ccx_seconds']} s")
    print(f"  {'rate':<14}{'solid':>12}{'massless':>12}{'massless/solid':>16}")
    for r in rows:
        u, f = units[r["rate"]]
        print(f"  {r['rate']:<14}{r['solid'] * f:>12.1f}{r['massless'] * f:>12.1f}"
              f"{r['diff'] * 100:>+15.1f}%  {u}")
    print(f"  {'leaf stress at the design load':<34}{'solid':>10}{'massless':>10}  MPa")
    for l in sol["leaves"]:
        d = l["massless_mpa"] / l["solid_mpa"] - 1
        print(f"  {l['half']:<6} leaf {l['leaf']:<3} at {l['solid_at_mm']:>7.0f} mm"
              f"{'':>8}{l['solid_mpa']:>10.1f}{l['massless_mpa']:>10.1f}  {d * 100:+.1f}%")


def check(rows, leaves, open_rates):
    """The issue's bounds; a rate named in `open_rates` is reported, not failed."""
    bad = []
    for r in rows:
        b = r["bound"]
        if b is None or abs(r["diff"]) <= b:
            continue
        if r["rate"] in open_rates:
            print(f"  OPEN {r['rate']}: massless {r['diff'] * 100:+.1f}% against the solid "
                  f"(bound {b * 100:.0f}%)")
        else:
            bad.append(f"{r['rate']} {r['diff'] * 100:+.1f}% (bound {b * 100:.0f}%)")
    for l in leaves:
        d = l["massless_mpa"] / l["solid_mpa"] - 1
        if abs(d) > STRESS_BOUND:
            bad.append(f"{l['half']} leaf {l['leaf']} stress {d * 100:+.1f}%")
    return bad


CONVERGENCE = [(20.0, 2, 2), (10.0, 2, 4), (5.0, 2, 4), (10.0, 3, 4), (10.0, 2, 6), (5.0, 3, 6)]


def convergence(config, rep, args):
    print(f"convergence of the solid model, {config} ({args.interface}):")
    print(f"  {'dx mm':>6}{'nt':>4}{'nw':>4}{'elements':>10}{'ccx s':>8}"
          + "".join(f"{n:>13}" for n, _, _ in RATES) + f"{'main leaf MPa':>15}")
    for dx, nt, nw in CONVERGENCE:
        sol = solve(rep, dx, nt, nw, args.friction, args.interface)
        r = sol["rates"]
        main = max(l["solid_mpa"] for l in sol["leaves"] if l["leaf"] == 1)
        print(f"  {dx:>6.0f}{nt:>4}{nw:>4}{sol['mesh']['elements']:>10}{sol['ccx_seconds']:>8.1f}"
              + "".join(f"{r[n]:>13.1f}" for n, _, _ in RATES) + f"{main:>15.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config")
    ap.add_argument("--leafhil", default=os.path.join(ROOT, "target", "release", "leafhil"))
    ap.add_argument("--dx", type=float, default=10.0)
    ap.add_argument("--nt", type=int, default=2)
    ap.add_argument("--nw", type=int, default=4)
    ap.add_argument("--friction", type=float, default=0.0)
    ap.add_argument("--interface", choices=["clipped", "sliding", "contact"], default="clipped")
    ap.add_argument("--keep")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--open", default="", help="rates known off, reported not failed (a,b)")
    ap.add_argument("--convergence", action="store_true")
    args = ap.parse_args()
    if shutil.which("ccx") is None:
        fail("ccx not found: apt-get install calculix-ccx")
    rep = bench(args.leafhil, args.config)
    if args.convergence:
        convergence(args.config, rep, args)
        return
    sol = solve(rep, args.dx, args.nt, args.nw, args.friction, args.interface, args.keep)
    rows = compare(rep, sol)
    if args.json:
        print(json.dumps({"config": args.config, "solid": sol, "rates": rows}))
    else:
        report(args.config, rep, sol, rows)
    if args.check:
        bad = check(rows, sol["leaves"], set(filter(None, args.open.split(","))))
        if bad:
            fail("the massless spring is off the solid: " + "; ".join(bad))
        print("solid referee: within the bounds")


if __name__ == "__main__":
    main()
