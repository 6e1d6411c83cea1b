#!/usr/bin/env python3
"""Someone else's readers and writers against leafhil's BLF and RPC-III files
(tests/formats_xcheck.rs drives it; `pip install python-can rpc3-file`).

  blf-read FILE.blf EXPECT.log        python-can's BLFReader reads leafhil's BLF; every frame
                                      equals the candump log's (ID, 29-bit, FD, BRS, data,
                                      time to the µs, sent): prints `ok N`.
  blf-write IN.log OUT.blf            python-can's BLFWriter writes IN's frames.
  rpc-read FILE.rsp LOOP.csv float|int16
                                      rpc3-file reads leafhil's RPC-III; every channel equals
                                      its loop.csv column (float32 exactly; int16 within one
                                      step); prints the channels' names and units as JSON.
  mf4-read FILE.mf4 LOOP.csv SIGNALS.csv BINDS.json DBC
                                      asammdf and mdfreader read leafhil's MF4: every loop.csv
                                      column bit for bit in both; asammdf's bus-logging
                                      extraction with the DBC gives, signal by signal (BINDS:
                                      [message, signal, signals.csv column]), the values the
                                      rig decoded in signals.csv, each within 2 ms of when the
                                      rig saw it; prints channels, units, events as JSON.
  rpc-write OUT.drv OUT.csv float|int16
                                      rpc3-file writes a 2 kHz drive file (VERT_DISP in m,
                                      LAT_FORCE in kN); OUT.csv is the same drive as a leafhil
                                      CSV trace (z.z_mm, y.fy_n) made from the values the file
                                      holds, converted as the channel map says (× 1000).
"""

import json
import math
import os
import struct
import sys

import can


def blf_read(path, expect_path):
    ours = list(can.BLFReader(path))
    ref = list(can.CanutilsLogReader(expect_path))
    if len(ours) != len(ref):
        sys.exit(f"{path}: {len(ours)} frames, {expect_path} has {len(ref)}")
    for i, (a, b) in enumerate(zip(ours, ref)):
        same = (
            a.arbitration_id == b.arbitration_id
            and a.is_extended_id == b.is_extended_id
            and a.is_fd == b.is_fd
            and bytes(a.data) == bytes(b.data)
            and not a.is_rx
            and not a.is_remote_frame
            and not a.is_error_frame
            and abs(a.timestamp - b.timestamp) < 1e-6
        )
        if b.is_fd:
            # candump -L carries no BRS flag: leafhil writes FD frames with BRS set.
            same = same and a.bitrate_switch
        if not same:
            sys.exit(f"frame {i}: python-can read {a}, the log has {b}")
    print(f"ok {len(ours)}")


def blf_write(src, dst):
    with can.BLFWriter(dst) as w:
        for m in can.CanutilsLogReader(src):
            w.on_message_received(m)


def rpc_read(path, loop_csv, kind):
    import numpy as np
    import rpc3

    rpc3.rpc3.progressbar = False
    channels, params = rpc3.read(path)
    with open(loop_csv) as f:
        header = f.readline().strip().split(",")
        rows = np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)
    want = "FLOATING_POINT" if kind == "float" else "SHORT_INTEGER"
    if params.get("DATA_TYPE") != want:
        sys.exit(f"{path}: DATA_TYPE {params.get('DATA_TYPE')}, expected {want}")
    if not math.isclose(float(params["DELTA_T"]), 0.001):
        sys.exit(f"{path}: DELTA_T {params['DELTA_T']}")
    out = []
    for ch in channels:
        col = rows[:, header.index(ch.name)]
        if len(ch.data) != len(col):
            sys.exit(f"{ch.name}: {len(ch.data)} samples, loop.csv has {len(col)}")
        if kind == "float":
            bad = np.nonzero(ch.data != col.astype(np.float32))[0]
            if len(bad):
                i = bad[0]
                sys.exit(f"{ch.name} sample {i}: {ch.data[i]} != float32({col[i]})")
        else:
            # rpc3-file scales int16 into float32: allow that rounding on top of one step.
            err = np.abs(ch.data.astype(np.float64) - col)
            tol = ch.resolution + np.abs(col) * 2.0**-23
            if np.any(err > tol):
                i = int(np.argmax(err - tol))
                sys.exit(f"{ch.name} sample {i}: {ch.data[i]} vs {col[i]}, step {ch.resolution}")
        out.append([ch.name, ch.unit])
    print(json.dumps(out))


def rpc_write(drv, csv_path, kind):
    import numpy as np
    import rpc3

    rpc3.rpc3.progressbar = False
    dt = 0.0005
    n = 6000
    t = np.arange(n) * dt
    vert_m = 0.03 * np.sin(2 * np.pi * 1.5 * t) * np.minimum(t / 0.5, 1.0)
    lat_kn = 4.0 * np.sin(2 * np.pi * 0.7 * t + 0.3)
    # rpc3-file names its output .rpc, .rpc3 or .rsp (it appends .rpc to anything else).
    made = drv + ".rpc"
    rpc3.write(
        made,
        [rpc3.Channel("VERT_DISP", "m", dt, vert_m), rpc3.Channel("LAT_FORCE", "kN", dt, lat_kn)],
        datatype=float if kind == "float" else int,
        pts_per_group=1024,
        overwrite=True,
    )
    os.replace(made, drv)
    # What the file holds, as leafhil reads it: float32 widened, or int16 × SCALE in float64.
    with open(drv, "rb") as f:
        raw = f.read()
    params = {}
    for i in range(0, 512 * 64, 128):
        key = raw[i : i + 32].rstrip(b"\0 ").decode("latin-1")
        if not key:
            break
        params[key] = raw[i + 32 : i + 128].rstrip(b"\0 ").decode("latin-1")
    head = int(params["NUM_HEADER_BLOCKS"]) * 512
    ppg = int(params["PTS_PER_GROUP"])
    groups = -(-int(params["FRAMES"]) // (ppg // int(params["PTS_PER_FRAME"])))
    size, code = (4, "<f") if kind == "float" else (2, "<h")
    held = [[], []]
    for g in range(groups):
        for c in range(2):
            at = head + (g * 2 + c) * ppg * size
            vals = struct.unpack(f"{code[0]}{ppg}{code[1]}", raw[at : at + ppg * size])
            if kind == "float":
                held[c].extend(float(v) for v in vals)
            else:
                scale = float(params[f"SCALE.CHAN_{c + 1}"])
                held[c].extend(float(v) * scale for v in vals)
    with open(csv_path, "w") as f:
        f.write("time [s],z.z_mm [mm],y.fy_n [N]\n")
        for k in range(n):
            f.write(f"{k * dt!r},{held[0][k] * 1000.0!r},{held[1][k] * 1000.0!r}\n")


def mf4_read(path, loop_csv, signals_csv, binds_json, dbc):
    import asammdf
    import mdfreader
    import numpy as np

    with open(loop_csv) as f:
        header = f.readline().strip().split(",")
        rows = np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)
    m = asammdf.MDF(path)
    y = mdfreader.Mdf(path)
    channels = []
    for i, name in enumerate(header):
        want = rows[:, i]
        for who, got in (
            ("asammdf", m.get(name).samples),
            ("mdfreader", np.asarray(y.get_channel_data(name))),
        ):
            got = got.astype(np.float64) if name in ("cycle", "t_ns") else got
            if len(got) != len(want) or not np.array_equal(got.view(np.uint64), want.view(np.uint64)):
                sys.exit(f"{who}: channel {name} differs from loop.csv")
        unit = m.get(name).unit
        if y.get_channel_unit(name) != unit:
            sys.exit(f"{name}: asammdf reads unit {unit!r}, mdfreader {y.get_channel_unit(name)!r}")
        channels.append([name, unit])
    t = m.get("t")
    if not np.array_equal(t.samples, rows[:, 1] * 1e-9):
        sys.exit("the time master is not t_ns in s")
    events = []
    for ev in m._mdf.events:
        events.append([round(ev.value, 9), ev.name, ev.comment])
    # The bus log, decoded by asammdf with the DBC, against what the rig decoded.
    ex = m.extract_bus_logging({"CAN": [(dbc, 0)]})
    where = {}
    for gi, g in enumerate(ex.groups):
        for ci, c in enumerate(g.channels):
            where.setdefault(c.name, []).append((gi, ci))
    with open(signals_csv) as f:
        f.readline()
        sig_rows = np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)
    tick_t = sig_rows[:, 0]

    def changes(t, v):
        keep = ~np.isnan(v)
        t, v = t[keep], v[keep]
        if len(v) == 0:
            return t, v
        first = np.concatenate(([True], v[1:] != v[:-1]))
        return t[first], v[first]

    checked = 0
    for message, signal, col in json.load(open(binds_json)):
        places = where.get(signal, [])
        if len(places) != 1:
            sys.exit(f"{message}.{signal}: {len(places)} extracted channels of that name")
        gi, ci = places[0]
        s = ex.get(signal, group=gi, index=ci)
        at, av = changes(s.timestamps, s.samples.astype(np.float64))
        rt, rv = changes(tick_t, sig_rows[:, col])
        if len(av) != len(rv) or not np.allclose(av, rv, rtol=1e-12, atol=0.0):
            n = min(len(av), len(rv))
            k = next((i for i in range(n) if not np.isclose(av[i], rv[i], rtol=1e-12, atol=0.0)), n)
            sys.exit(
                f"{message}.{signal}: asammdf decodes {len(av)} changes, the rig {len(rv)}; "
                f"first difference at change {k}"
            )
        # The first value may appear a period late: a receiver of an alive-countered message
        # takes its second frame as the first one it trusts.
        lag = np.abs(at - rt)[1:]
        if len(lag) and lag.max() > 0.002:
            sys.exit(f"{message}.{signal}: a change {lag.max()} s from when the rig saw it")
        checked += 1
    print(json.dumps({"channels": channels, "events": events, "signals": checked}))


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    {
        "blf-read": blf_read,
        "blf-write": blf_write,
        "mf4-read": mf4_read,
        "rpc-read": rpc_read,
        "rpc-write": rpc_write,
    }[cmd](*args)
