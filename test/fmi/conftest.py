"""The FMUs of `intarder fmu build`, built once per suite (test/conftest.RunOnce: shared by the xdist
workers and by the graph tests of test/fmi/test_fmu_graph.py), and the extraction cache they run from."""
import os

import pytest

from intarder_ros.fmi.plants import PLANTS


@pytest.fixture(scope="session")
def fmus(run_once):
    """{model: path of its FMU}; every FMU process of the suite extracts into one cache (INTARDER_FMU_CACHE)."""
    from intarder_ros.fmi.build import build

    def make(folder):
        folder.mkdir(parents=True, exist_ok=True)
        return {m: str(build(m, folder / f"{m}.fmu")) for m in PLANTS}

    folder, paths = run_once("fmus", make)
    os.environ["INTARDER_FMU_CACHE"] = str(folder / "cache")
    return {m: folder / f"{m}.fmu" for m in paths}


from graph.conftest import mountain_runs  # noqa: E402,F401  (the native sim-time runs the FMU runs are compared with)
