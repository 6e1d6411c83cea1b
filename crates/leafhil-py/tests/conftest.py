"""Fixtures: the tests run from the repository's root (the configs and load cases are
there), and the distributed engines are started once for the session and always stopped."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True, scope="session")
def at_root():
    old = os.getcwd()
    os.chdir(ROOT)
    yield ROOT
    os.chdir(old)


@pytest.fixture(scope="session")
def ray_local():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="session")
def dask_client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@pytest.fixture(scope="session")
def k1_record(tmp_path_factory):
    """K1 replayed through the whole stack, its record kept."""
    import leafhil

    d = tmp_path_factory.mktemp("k1")
    df = leafhil.replay("config/loadcases/K1.toml", record=d)
    return d, df
