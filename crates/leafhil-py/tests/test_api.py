"""The bench, records, verification and the fit, through the package."""

import json
import shutil

import numpy as np
import pytest

import leafhil


def test_bench_is_the_virtual_benchs_report():
    b = leafhil.bench("config/rig_spring.toml")
    # docs/model.md: the rig spring's vertical rate is 481.5 N/mm against the solid's 480.9.
    assert b["vertical_rate_n_per_m"] == pytest.approx(481_500, rel=2e-3)
    assert b["design_load_n"] == 50_000
    assert len(b["leaves"]) == 12
    truck = leafhil.bench("config/truck_3axle.toml")
    assert set(truck["parts"]) == {"front.left", "front.right", "rear"}
    assert "vertical_rate_n_per_m" in truck["parts"]["front.left"]
    with pytest.raises(leafhil.ConfigError, match="cannot read"):
        leafhil.bench("config/nothing.toml")


def test_a_tampered_record_fails_verify_at_its_cycle_and_output(k1_record, tmp_path):
    d, _ = k1_record
    t = tmp_path / "t"
    shutil.copytree(d, t)
    # Change one output of row 1234 and make the record whole again around it.
    lines = (t / "loop.csv").read_text().splitlines(keepends=True)
    cells = lines[1235].split(",")
    col = lines[0].split(",").index("out:z.fz_n")
    cells[col] = repr(float(cells[col]) + 1.0)
    lines[1235] = ",".join(cells)
    (t / "loop.csv").write_text("".join(lines))
    meta = json.loads((t / "meta.json").read_text())
    import hashlib

    meta["sha256"] = hashlib.sha256((t / "loop.csv").read_bytes()).hexdigest()
    (t / "meta.json").write_text(json.dumps(meta))
    v = leafhil.verify(t)
    assert not v["ok"]
    assert v["first_mismatch"]["cycle"] == 1234
    assert v["first_mismatch"]["output"] == "z.fz_n"
    # Unsealed (the hash not mended): not whole, refused with its file.
    (t / "meta.json").write_text(json.dumps({**meta, "sha256": "0" * 64}))
    with pytest.raises(leafhil.RecordError, match="loop.csv"):
        leafhil.verify(t)


def test_a_killed_records_whole_rows_read_and_verify_and_its_torn_row_is_left_out(
    k1_record, tmp_path
):
    d, full = k1_record
    t = tmp_path / "killed"
    shutil.copytree(d, t)
    raw = (t / "loop.csv").read_bytes()
    cut = raw.index(b"\n", len(raw) // 2) + 40  # 40 bytes into a row
    (t / "loop.csv").write_bytes(raw[:cut])
    meta = json.loads((t / "meta.json").read_text())
    for k in ("rows", "last_cycle", "sha256", "complete"):
        meta.pop(k, None)
    (t / "meta.json").write_text(json.dumps(meta))
    df = leafhil.read_record(t)
    assert df.attrs["cut_short"]
    n = raw[:cut].count(b"\n") - 1
    assert len(df) == n and df.attrs["torn"] == n + 2
    assert np.array_equal(df.to_numpy(), full.iloc[:n].to_numpy())
    v = leafhil.verify(t)
    assert v["ok"] and v["cycles"] == n
    assert v["killed"]["last_cycle"] == n - 1 and v["killed"]["torn"][0] == n + 2


def test_fit_finds_the_friction_a_run_was_made_with(tmp_path):
    text = open("config/rig_spring.toml").read()
    assert "coulomb_n" in text
    made = tmp_path / "made.toml"
    start = tmp_path / "start.toml"
    import re

    made.write_text(re.sub(r"coulomb_n = [0-9.]+", "coulomb_n = 1800.0", text, count=1))
    start.write_text(re.sub(r"coulomb_n = [0-9.]+", "coulomb_n = 1000.0", text, count=1))
    m = leafhil.Model(made)
    x = m.case_inputs("config/loadcases/K1.toml")
    y = m.run(x)
    import pandas as pd

    # The run as a record's loop.csv: `in:` columns drive the model, `out:` ones are measured.
    cols = {"cycle": np.arange(len(x)), "t_ns": (np.arange(len(x)) + 1) * 1_000_000}
    cols.update({f"in:{n}": x[:, i] for i, n in enumerate(m.input_names)})
    cols.update({f"out:{n}": y[:, i] for i, n in enumerate(m.output_names)})
    (tmp_path / "run").mkdir()
    measured = tmp_path / "run" / "loop.csv"
    pd.DataFrame(cols).to_csv(measured, index=False)
    r = leafhil.fit(
        measured,
        start,
        ["friction.coulomb_n=500..4000"],
        targets=["z.fz_n"],
        starts=1,
        output=tmp_path / "fitted.toml",
    )
    (p,) = r["params"]
    assert p["key"] == "friction.coulomb_n" and p["identifiable"]
    assert p["value"] == pytest.approx(1800.0, rel=1e-4)
    fitted = leafhil.Model(tmp_path / "fitted.toml")
    assert f"coulomb_n = {p['value']!r}" in fitted.config_text
    with pytest.raises(ValueError, match="nothing"):
        leafhil.fit(measured, start, ["nothing"])


def test_an_older_formats_record_reads_with_its_own_ports_and_verifies():
    d = "tests/fixtures/records/mixed_x86_64"
    df = leafhil.read_record(d)
    assert df.attrs["meta"]["format"] == "leafhil loop record 3"
    # Format 3 had no per-leaf outputs: its model is rebuilt as it was made.
    assert not any(o.endswith("stress_mpa") and ".leaf" in o for o in df.attrs["outputs"])
    assert list(df.columns[2:]) == [f"in:{n}" for n in df.attrs["inputs"]] + [
        f"out:{n}" for n in df.attrs["outputs"]
    ]
    assert leafhil.verify(d)["ok"]
