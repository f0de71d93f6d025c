import os

import pytest


@pytest.fixture(scope="session")
def dask_cluster():
    """One local Dask cluster (2 worker processes on 127.0.0.1) for every test that needs one, started under
    the deterministic worker environment docs/reproduce.md asks Dask workers to use."""
    from distributed import LocalCluster

    from sphere_mpc.experiments.runner import deterministic_env

    os.environ.update(deterministic_env())
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        yield cluster
