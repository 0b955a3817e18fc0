"""Dask: evaluating on a real local cluster (scheduler + workers on loopback) == local."""

import pytest

from pipeline.design import load_design
from pipeline.ga.run import optimize

from ga_helpers import run_files, tiny_design

distributed = pytest.importorskip("distributed")


@pytest.mark.dask
@pytest.mark.slow
def test_dask_cluster_gives_the_local_result(tmp_path):
    design = load_design(tiny_design(tmp_path, generations=2))
    # and the screened GA, whose finalists are traced from the photon after the screening's
    ga = load_design(tiny_design(tmp_path, optimizer="ga", population=20, generations=2, photons=400,
                                 name="ga.toml"))
    assert ga.ga.screened()
    optimize(design, tmp_path / "local")
    optimize(ga, tmp_path / "ga-local")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  protocol="tcp") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        optimize(design, tmp_path / "dask", scheduler=cluster.scheduler_address)
        optimize(ga, tmp_path / "ga-dask", scheduler=cluster.scheduler_address)
    assert run_files(tmp_path / "local") == run_files(tmp_path / "dask")
    assert run_files(tmp_path / "ga-local") == run_files(tmp_path / "ga-dask")
