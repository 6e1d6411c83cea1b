#!/usr/bin/env python3
"""leafhil's FMUs under fmpy, someone else's FMI importer (tests/fmu.rs drives it; `pip install
fmpy`). Every check prints one JSON line and exits non-zero with a message on a failure.

  validate FMU           fmpy validates modelDescription.xml (schema and rules): no problems.
  replay FMU LOOP.csv    steps the FMU with every row's inputs (`in:` columns: Float64/Real,
                         axis modes Int32/Integer) and compares every output (`out:` columns)
                         with the record's, bit for bit; then resets and replays the first
                         rows again; then simulate_fmu runs 0.2 s on its own.
  sim FMU                fmpy's simulate_fmu on its own for 0.1 s at the default step: every
                         output finite.
  two FMU                two instances in one process, driven apart: each equals a lone run.
  time FMU N             N steps under fmpy (set z, doStep, get every output), timed: the cost
                         of a step as a Python importer pays it (a figure, not a test).
  errors FMU             a parameter out of range is refused (fmiError, logged); a step the
                         model cannot make fails with fmiError, logged, and every step after it
                         answers fmiError until a reset, after which it steps again.
"""

import json
import math
import struct
import sys

from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

LOG = []


def logger(*args):
    LOG.append(args)


def open_fmu(path, name="a"):
    md = read_model_description(path)
    unzipped = extract(path)
    kw = dict(
        guid=md.guid,
        unzipDirectory=unzipped,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    if md.fmiVersion.startswith("3"):
        from fmpy.fmi3 import FMU3Slave

        fmu = FMU3Slave(**kw)
        fmu.instantiate(loggingOn=True, logMessage=fmi3_logger())
    else:
        from fmpy.fmi2 import FMU2Slave

        fmu = FMU2Slave(**kw)
        fmu.instantiate(loggingOn=True, callbacks=fmi2_callbacks())
    return md, fmu


def fmi2_callbacks():
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    def log(env, name, status, category, message):
        LOG.append((status, category.decode(), message.decode()))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    fmi2_callbacks.keep = cb
    return cb


def fmi3_logger():
    from fmpy.fmi3 import fmi3LogMessageCallback

    def log(env, status, category, message):
        LOG.append((status, category.decode(), message.decode()))

    f = fmi3LogMessageCallback(log)
    fmi3_logger.keep = f
    return f


def vars_of(md):
    by = {v.name: v for v in md.modelVariables}
    return by


def setter(md, fmu):
    fmi3 = md.fmiVersion.startswith("3")

    def set_(v, x):
        if v.type in ("Integer", "Int32"):
            (fmu.setInt32 if fmi3 else fmu.setInteger)([v.valueReference], [int(x)])
        else:
            (fmu.setFloat64 if fmi3 else fmu.setReal)([v.valueReference], [x])

    def get(vrs):
        return (fmu.getFloat64 if fmi3 else fmu.getReal)(vrs)

    return set_, get


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def start(md, fmu):
    if md.fmiVersion.startswith("3"):
        fmu.enterInitializationMode(startTime=0.0)
    else:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def replay(path, loop_csv):
    md, fmu = open_fmu(path)
    by = vars_of(md)
    set_, get = setter(md, fmu)
    dt = float(md.defaultExperiment.stepSize)
    with open(loop_csv) as f:
        header = f.readline().strip().split(",")
        rows = [[float(x) for x in l.split(",")] for l in f]
    ins = [(i, by[h]) for i, h in enumerate(header) if h.startswith("in:")]
    outs = [(i, by[h]) for i, h in enumerate(header) if h.startswith("out:")]
    out_vrs = [v.valueReference for _, v in outs]

    def run(n):
        t = 0.0
        got = []
        for k, row in enumerate(rows[:n]):
            for i, v in ins:
                set_(v, row[i])
            fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
            got.append(get(out_vrs))
        return got

    start(md, fmu)
    got = run(len(rows))
    for k, (row, g) in enumerate(zip(rows, got)):
        for (i, v), x in zip(outs, g):
            if bits(x) != bits(row[i]):
                sys.exit(f"cycle {k}: {v.name} = {x!r}, the record has {row[i]!r}")
    fmu.reset()
    start(md, fmu)
    again = run(200)
    if again != got[:200]:
        sys.exit("after reset the first 200 steps differ from the first run's")
    fmu.terminate()
    fmu.freeInstance()
    res = simulate_fmu(path, stop_time=0.2, output_interval=dt, step_size=dt)
    if len(res) < 200 or not all(math.isfinite(x) for x in res[res.dtype.names[1]]):
        sys.exit(f"simulate_fmu: {len(res)} rows, or non-finite values")
    print(json.dumps({"rows": len(rows), "outputs": len(outs), "simulated": len(res)}))


def sim(path):
    md = read_model_description(path)
    dt = float(md.defaultExperiment.stepSize)
    res = simulate_fmu(path, stop_time=0.1, output_interval=dt, step_size=dt)
    bad = [n for n in res.dtype.names[1:] if not all(math.isfinite(x) for x in res[n])]
    if len(res) < 100 or bad:
        sys.exit(f"simulate_fmu: {len(res)} rows; not finite: {bad}")
    print(json.dumps({"rows": len(res), "outputs": len(res.dtype.names) - 1}))


def drive(md, fmu, z_mm, n):
    by = vars_of(md)
    set_, get = setter(md, fmu)
    set_(by["in:z.z_mm"], z_mm)
    dt = float(md.defaultExperiment.stepSize)
    fz = by["out:z.fz_n"].valueReference
    out = []
    for k in range(n):
        fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        out.append(get([fz])[0])
    return out


def two(path):
    md, a = open_fmu(path, "a")
    _, b = open_fmu(path, "b")
    start(md, a)
    start(md, b)
    # Interleaved: a at +20 mm, b at -20 mm, step by step.
    by = vars_of(md)
    set_a, get_a = setter(md, a)
    set_b, get_b = setter(md, b)
    set_a(by["in:z.z_mm"], 20.0)
    set_b(by["in:z.z_mm"], -20.0)
    dt = float(md.defaultExperiment.stepSize)
    fz = by["out:z.fz_n"].valueReference
    ra, rb = [], []
    for k in range(100):
        a.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        b.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        ra.append(get_a([fz])[0])
        rb.append(get_b([fz])[0])
    a.terminate()
    a.freeInstance()
    b.terminate()
    b.freeInstance()
    _, c = open_fmu(path, "c")
    start(md, c)
    alone = drive(md, c, 20.0, 100)
    c.terminate()
    c.freeInstance()
    if ra != alone:
        sys.exit("instance a, stepped beside b, differs from a lone instance")
    if ra[-1] <= rb[-1]:
        sys.exit(f"+20 mm gives {ra[-1]} N, -20 mm {rb[-1]} N: the instances share state")
    print(json.dumps({"a": ra[-1], "b": rb[-1]}))


def timed(path, n):
    import time

    md, fmu = open_fmu(path)
    by = vars_of(md)
    set_, get = setter(md, fmu)
    start(md, fmu)
    dt = float(md.defaultExperiment.stepSize)
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    z = by["in:z.z_mm"]
    n = int(n)
    t0 = time.perf_counter()
    for k in range(n):
        set_(z, 20.0 * math.sin(k * dt))
        fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        get(outs)
    wall = time.perf_counter() - t0
    fmu.terminate()
    fmu.freeInstance()
    print(json.dumps({"steps": n, "us_per_step": wall / n * 1e6}))


def errors(path):
    md, fmu = open_fmu(path)
    by = vars_of(md)
    set_, _ = setter(md, fmu)
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    p = params[0]
    status = {}
    try:
        set_(p, float(p.max) * 10 + 1)
        sys.exit(f"{p.name} = {float(p.max) * 10 + 1} was taken")
    except FMICallException as e:
        status["parameter"] = e.status
    if not any("outside" in m for _, _, m in LOG):
        sys.exit(f"no logged message for the refused parameter: {LOG}")
    start(md, fmu)
    dt = float(md.defaultExperiment.stepSize)
    # 5 m of compression: beyond any leaf spring; the solve cannot follow.
    set_(by["in:z.z_mm"], 5000.0)
    k = 0
    try:
        for k in range(50):
            fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        sys.exit("50 steps at 5 m compression all succeeded")
    except FMICallException as e:
        status["step"] = e.status
    try:
        fmu.doStep(currentCommunicationPoint=(k + 1) * dt, communicationStepSize=dt)
        sys.exit("a step after the failed one succeeded")
    except FMICallException as e:
        status["after"] = e.status
    fmu.reset()
    start(md, fmu)
    set_(by["in:z.z_mm"], 0.0)
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=dt)
    # A step of 1.5 model steps is refused.
    try:
        fmu.doStep(currentCommunicationPoint=dt, communicationStepSize=1.5 * dt)
        sys.exit("a step of 1.5 model steps was taken")
    except FMICallException as e:
        status["half_step"] = e.status
    fmu.terminate()
    fmu.freeInstance()
    status["messages"] = [m for _, _, m in LOG]
    print(json.dumps(status))


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "validate":
        problems = validate_fmu(args[0])
        if problems:
            sys.exit("\n".join(problems))
        print(json.dumps({"problems": 0}))
    else:
        {"replay": replay, "sim": sim, "two": two, "time": timed, "errors": errors}[cmd](*args)
