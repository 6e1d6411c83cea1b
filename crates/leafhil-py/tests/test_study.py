"""Design studies: the same DataFrame on every engine; a failed design or a lost worker is a
row with its error, never a lost study."""

import os
import sys

import numpy as np
import pandas as pd
import pytest

import leafhil

CASES = ["config/loadcases/K1.toml", "config/loadcases/K2.toml", "bench"]
CONFIG = "config/rig_spring.toml"


def designs():
    grid = [
        {"spring.*.leaves[*].thickness_mm": t, "friction.coulomb_n": c}
        for t in (13.0, 14.5)
        for c in (1500.0, 3000)
    ]
    # The model refuses this one: each of its cases is a row that says why.
    return grid + [{"spring.design_load_n": -1.0, "friction.coulomb_n": 2500.0}]


def peak_fz_rate(run):
    """A user's metric: the largest rate of change of the vertical force [N/s]."""
    return float(np.max(np.abs(np.diff(run.output("z.fz_n")))) / 1e-3)


@pytest.fixture(scope="module")
def local():
    return leafhil.study(designs(), CASES, config=CONFIG, metrics=None, engine="local")


def test_a_study_has_a_row_per_task_with_the_designs_keys_and_the_librarys_metrics(local):
    assert len(local) == len(designs()) * len(CASES)
    assert list(local.columns[:5]) == [
        "design",
        "spring.*.leaves[*].thickness_mm",
        "friction.coulomb_n",
        "spring.design_load_n",
        "case",
    ]
    assert local.columns[-1] == "error"
    good = local[local.error.isna()]
    assert len(good) == 12
    k1 = good[good.case == "K1"].set_index("design")
    # Thicker leaves: stiffer, and more friction: a wider loop.
    assert k1.loc[2, "vertical_rate_n_per_mm"] > 1.2 * k1.loc[0, "vertical_rate_n_per_mm"]
    assert k1.loc[1, "hysteresis_j"] > 1.5 * k1.loc[0, "hysteresis_j"]
    bench = good[good.case == "bench"].set_index("design")
    assert (bench["bench.vertical_rate_n_per_m"] > 0).all()
    assert k1["bench.vertical_rate_n_per_m"].isna().all()
    bad = local[local.design == 4]
    assert len(bad) == 3
    assert bad.error.str.contains(r"rig_spring.toml:\d+: key `spring.design_load_n` = -1").all()


def test_ray_and_dask_give_the_local_dataframe_bit_for_bit(local, ray_local, dask_client):
    on_ray = leafhil.study(designs(), CASES, config=CONFIG, engine="ray")
    pd.testing.assert_frame_equal(on_ray, local, check_exact=True)
    on_dask = leafhil.study(designs(), CASES, config=CONFIG, engine="dask", client=dask_client)
    pd.testing.assert_frame_equal(on_dask, local, check_exact=True)
    # One task a batch: more engine tasks, the same rows.
    one = leafhil.study(designs(), CASES, config=CONFIG, engine="dask", batch_size=1)
    pd.testing.assert_frame_equal(one, local, check_exact=True)


def test_a_metric_function_runs_where_the_task_runs(ray_local):
    # A function of an importable module travels by reference, and Ray's workers do not
    # import pytest's test files: this one is sent by value, as a script's own functions are.
    ray_local.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    got = {
        e: leafhil.study(
            designs()[:2],
            CASES[:1],
            config=CONFIG,
            metrics=["fz_max_n", peak_fz_rate],
            engine=e,
        )
        for e in ("local", "ray")
    }
    pd.testing.assert_frame_equal(got["local"], got["ray"], check_exact=True)
    df = got["local"]
    assert list(df.columns) == [
        "design",
        "spring.*.leaves[*].thickness_mm",
        "friction.coulomb_n",
        "case",
        "fz_max_n",
        "peak_fz_rate",
        "error",
    ]
    # ±40 mm at 1 Hz on ~330 N/mm is some 80 kN/s at the zero crossing; the friction's
    # step at each reversal is steeper, and steeper the more friction there is.
    assert df.peak_fz_rate[0] > 8e4
    assert df.peak_fz_rate[1] > 1.3 * df.peak_fz_rate[0]


def die(run):
    os._exit(3)


def test_a_lost_worker_is_rows_with_their_error_not_a_lost_study(ray_local):
    df = leafhil.study(
        designs()[:2],
        CASES[:1],
        config=CONFIG,
        metrics=["fz_max_n", die],
        engine="ray",
        batch_size=1,
    )
    assert len(df) == 2
    assert df.error.str.contains("the engine lost this task's batch").all()


def test_bad_arguments_are_refused_before_any_task_runs():
    with pytest.raises(ValueError, match="metric 'fz_peak'"):
        leafhil.study(designs(), CASES, config=CONFIG, metrics=["fz_peak"])
    with pytest.raises(ValueError, match="engine 'spark'"):
        leafhil.study(designs(), CASES, config=CONFIG, engine="spark")
    with pytest.raises(leafhil.ConfigError, match="K9.toml: cannot read"):
        leafhil.study(designs(), ["config/loadcases/K9.toml"], config=CONFIG)
    with pytest.raises(TypeError, match=r"designs\[0\]: key 3"):
        leafhil.study([{3: 1.0}], CASES, config=CONFIG)
    bad = leafhil.study([{"spring.nothing[2].x": 1.0}], CASES[:1], config=CONFIG)
    assert "spring.nothing[2].x" in bad.error[0]
