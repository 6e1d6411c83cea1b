"""examples/python run as a user runs them (small sizes), and write what they say."""

import subprocess
import sys

import pytest


def run(args, tmp_path):
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=300, check=True
    ).stdout


def test_the_rate_map_draws_the_grid(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "map.png"
    text = run(["examples/python/rate_map.py", "--n", "4", "--out", str(out)], tmp_path)
    assert "16 designs, 0 refused" in text
    assert out.stat().st_size > 10_000


def test_the_tolerance_study_runs_its_population(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "tol.png"
    text = run(
        ["examples/python/tolerance_study.py", "--n", "30", "--engine", "local", "--out", str(out)],
        tmp_path,
    )
    assert "30 of 30 springs ran" in text
    assert out.stat().st_size > 10_000


def test_the_own_loop_drops_the_mass_and_it_settles(tmp_path):
    text = run(["examples/python/own_loop.py"], tmp_path)
    peak = float(text.split("peak force ")[1].split(" N")[0])
    # Let go 30 mm up on ~480 N/mm it falls through the design position: more than the design
    # load, less than twice it.
    assert 50_000 < peak < 100_000, text
