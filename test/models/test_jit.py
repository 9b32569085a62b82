"""models/jit.py: numba's start-up without scipy's BLAS, and the processes that compile nothing."""
import json
import subprocess
import sys

from intarder_ros.graph import processes

ENGINE_RUN = """
import json, sys
from intarder_ros.sim import engine, scenario
s = engine.run(scenario.load("retarder_step_500rpm_20pct"), progress=False).summary
import numba.np.arraymath as arraymath
print(json.dumps({"blas_probed": arraymath._HAVE_BLAS, "scipy_linalg": "scipy.linalg" in sys.modules,
                  "torque": s["max_torque_ds_Nm"]}))
"""


def test_a_model_run_loads_no_blas():
    """Every model function compiled or loaded from the cache in a fresh process (the in-process engine
    steps them all), and scipy's linear algebra was never imported: numba's start-up probe was skipped
    (0.41 CPU-s a process) and no model routine asked for BLAS when it compiled."""
    out = subprocess.run([sys.executable, "-c", ENGINE_RUN], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r == {"blas_probed": False, "scipy_linalg": False, "torque": r["torque"]}
    assert r["torque"] > 100.0  # the run braked: the models really ran


def test_the_processes_that_step_no_model_start_without_numba(tmp_path):
    """A run's recorder, gateway and live view get njit as a pass-through; the model nodes, the container
    and the harness do not (processes.STEP_NO_MODEL: why not the harness)."""
    g = processes.GraphRun(out_dir=tmp_path, env={"PATH": "/usr/bin:/bin"})
    probe = [sys.executable, "-c", "import os; print(os.environ.get('INTARDER_NO_NUMBA'))"]
    names = ("test_harness", "bag_recorder", "can_gateway", "live_view", "retarder_plant", "container")
    procs = [g.start(n, probe) for n in names]
    for p in procs:
        p.popen.wait(timeout=30)
    seen = {p.name: p.log.read_text().strip() for p in procs}
    assert seen == {"test_harness": "None", "bag_recorder": "1", "can_gateway": "1", "live_view": "1",
                    "retarder_plant": "None", "container": "None"}
