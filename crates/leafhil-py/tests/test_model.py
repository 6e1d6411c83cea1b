"""leafhil.Model: the loop's outputs bit for bit, from numpy, with the lock released; bad
arrays and configs refused with their index and message; no leak over many lifetimes."""

import threading

import numpy as np
import pytest

import leafhil


def bits(a):
    return np.ascontiguousarray(a).view(np.uint64)


def test_run_over_k1s_inputs_gives_the_loop_records_outputs_bit_for_bit(k1_record):
    d, df = k1_record
    m = leafhil.Model(d / "model.toml")
    x = df[[f"in:{n}" for n in m.input_names]].to_numpy()
    want = df[[f"out:{n}" for n in m.output_names]].to_numpy()
    y = m.run(x)
    assert y.shape == want.shape == (7000, len(m.output_names))
    assert np.array_equal(bits(y), bits(want))
    # Run again after a reset, from a C-ordered copy: the same bits.
    m.reset()
    assert np.array_equal(bits(m.run(np.ascontiguousarray(x))), bits(want))
    # Row by row through step, half then the rest through run: the same bits.
    m.reset()
    rows = [m.step(r) for r in x[:100]]
    rest = m.run(x[100:])
    assert np.array_equal(bits(np.vstack(rows + [rest])), bits(want))


def test_the_record_replay_wrote_verifies_and_reads_with_its_units(k1_record):
    d, df = k1_record
    assert df.attrs["stats"]["verified"] is True
    assert df.attrs["stats"]["name"] == "K1"
    assert df.attrs["units"]["out:z.fz_n"] == "N"
    assert df.attrs["units"]["in:z.z_mm"] == "mm"
    assert not df.attrs["cut_short"]
    v = leafhil.verify(d)
    assert v["ok"] and v["cycles"] == 7000 and v["killed"] is None


def test_ports_units_modes_and_tunables_are_the_models():
    m = leafhil.Model("config/rig_spring.toml")
    assert len(m.input_names) == len(m.input_units) == 18
    assert len(m.output_names) == len(m.output_units) == 47
    assert "z.fz_n" in m.output_names and m.output_units[m.output_names.index("z.fz_n")] == "N"
    assert dict(m.axis_modes)["z"] == "z.mode"
    assert m.step_s == 0.001
    names = [t[0] for t in m.tunables]
    assert "design_load_n" in names
    at_rest = m.step(m.default_inputs())[m.output_names.index("z.fz_n")]
    old = m.set("design_load_n", 40000.0)
    assert old == 50000.0
    now = m.step({})[m.output_names.index("z.fz_n")]
    assert now == pytest.approx(40000.0, rel=1e-6) and at_rest == pytest.approx(50000.0, rel=1e-6)
    with pytest.raises(ValueError, match="design_load_n = 1000000000: outside 0…500000 N"):
        m.set("design_load_n", 1e9)
    with pytest.raises(KeyError, match="nothing: not a tunable"):
        m.set("nothing", 1.0)
    m.reset()
    assert m.step({})[m.output_names.index("z.fz_n")] == at_rest


def test_a_step_that_fails_says_so_and_keeps_the_last_outputs():
    m = leafhil.Model("config/rig_spring.toml")
    x = np.tile(m.default_inputs(), (3, 1))
    x[1, m.input_names.index("z.mode")] = 0.5  # no such mode
    y, ok = m.run(x, status=True)
    assert ok.tolist() == [True, False, True]
    assert np.array_equal(bits(y[1]), bits(y[0]))
    assert m.last_status[0] and not m.last_status[2]


def test_bad_arrays_are_refused_with_their_shape_dtype_or_index():
    m = leafhil.Model("config/rig_spring.toml")
    n = len(m.input_names)
    with pytest.raises(ValueError, match=r"shape \(n, 18\).*not shape \(3, 4\)"):
        m.run(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"not shape \(18,\)"):
        m.run(np.zeros(n))
    with pytest.raises(TypeError, match="not dtype int64"):
        m.run(np.zeros((3, n), dtype=np.int64))
    with pytest.raises(TypeError, match="not list"):
        m.run([[0.0] * n])
    x = np.zeros((5, n))
    x[3, 7] = np.inf
    with pytest.raises(ValueError, match=r"inputs\[3, 7\] \(z.z_mm\) is inf"):
        m.run(x)
    with pytest.raises(ValueError, match=r"inputs\[2\] \(brake.fx_n\) is NaN"):
        m.step([0.0, 0.0, float("nan")] + [0.0] * (n - 3))
    with pytest.raises(ValueError, match="3 values, expected 18"):
        m.step([0.0] * 3)
    with pytest.raises(KeyError, match="z.nothing: not an input"):
        m.step({"z.nothing": 1.0})


def test_bad_configs_raise_with_the_librarys_message(tmp_path):
    with pytest.raises(leafhil.ConfigError, match="nope.toml: cannot read"):
        leafhil.Model("nope.toml")
    text = open("config/rig_spring.toml").read().replace(
        "design_load_n = 50000", "design_load_n = -3"
    )
    assert "design_load_n = -3" in text
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(leafhil.ConfigError, match=r"bad.toml:\d+: key `spring.design_load_n` = -3"):
        leafhil.Model(p)
    with pytest.raises(leafhil.ConfigError, match=r"<text>:\d+: key `spring.design_load_n` = -3"):
        leafhil.Model(text)
    assert issubclass(leafhil.ConfigError, leafhil.LeafhilError)


def test_run_releases_the_lock_and_one_model_is_one_threads():
    m = leafhil.Model("config/rig_spring.toml")
    x = np.tile(m.default_inputs(), (300_000, 1))
    x[:, m.input_names.index("z.z_mm")] = 20.0 * np.sin(np.arange(len(x)) * 2e-3 * np.pi)
    spins = [0]
    seen = {}

    def runner():
        # Read with the lock held, right before and right after the run: what this thread
        # counted in between, it counted while the run ran.
        seen["before"] = spins[0]
        seen["y"] = m.run(x)
        seen["after"] = spins[0]

    t = threading.Thread(target=runner)
    t.start()
    busy = False
    while t.is_alive():
        spins[0] += 1
        if not busy and "before" in seen:
            try:  # the same model from a second thread while it runs: refused, never torn
                m.step({})
            except RuntimeError:
                busy = True
    t.join()
    # With the lock held through the run this thread could not count at all meanwhile.
    assert seen["after"] - seen["before"] > 1000, seen["after"] - seen["before"]
    assert busy
    assert seen["y"].shape == (300_000, len(m.output_names))


def rss_kib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4


def test_many_model_lifetimes_leak_nothing():
    x = None

    def life():
        nonlocal x
        m = leafhil.Model("config/rig_spring.toml")
        if x is None:
            x = np.tile(m.default_inputs(), (2000, 1))
        m.run(x)
        m.tunables

    for _ in range(20):
        life()
    before = rss_kib()
    for _ in range(200):
        life()
    grown = rss_kib() - before
    # A rig spring's model and its 2000×47 outputs take some 5 MiB: 200 kept would be 1 GiB.
    assert grown < 8 * 1024, f"{grown} KiB more after 200 lifetimes"


def test_run_writes_into_a_given_out_array_and_refuses_one_that_does_not_fit(k1_record):
    d, df = k1_record
    m = leafhil.Model(d / "model.toml")
    x = df[[f"in:{n}" for n in m.input_names]].to_numpy()
    want = df[[f"out:{n}" for n in m.output_names]].to_numpy()
    buf = np.full((len(x), len(m.output_names)), np.nan)
    got = m.run(x, out=buf)
    assert got is buf and np.array_equal(bits(buf), bits(want))
    no = len(m.output_names)
    with pytest.raises(ValueError, match=rf"out: expected .* shape \({len(x)}, {no}\), not shape \(3, {no}\)"):
        m.run(x, out=np.zeros((3, no)))
    with pytest.raises(TypeError, match="not dtype float32"):
        m.run(x, out=np.zeros((len(x), no), dtype=np.float32))
    with pytest.raises(ValueError, match="not C-contiguous"):
        m.run(x, out=np.zeros((no, len(x))).T)
    ro = np.zeros((len(x), no))
    ro.setflags(write=False)
    with pytest.raises(ValueError, match="out: "):
        m.run(x, out=ro)
