"""Sweep fixtures: the serial reference runs and a loopback Dask cluster."""
import pytest
from sweep_helpers import LONG, SMALL, outputs_by_case, write_spec

from intarder_ros.sweep import execute, spec
from intarder_ros.sweep.cluster import LoopbackCluster


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """Serial (in-process) runs of SMALL and LONG: {name: (spec, outputs_by_case)}."""
    out = {}
    for doc in (SMALL, LONG):
        d = tmp_path_factory.mktemp(f"serial_{doc['name']}")
        sp = spec.load(write_spec(d, doc))
        execute.run_sweep(sp, d / "run", workers=0, progress=False)
        out[doc["name"]] = (sp, outputs_by_case(d / "run", sp))
    return out


@pytest.fixture(scope="module")
def dask_cluster():
    """A real `dask scheduler` and two `dask worker` processes on 127.0.0.1, stopped at the end."""
    cluster = LoopbackCluster(n_workers=2).start()
    yield cluster
    cluster.stop(timeout_s=15.0)
