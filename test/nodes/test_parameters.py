"""Node parameters as given: every key of a shipped parameter file is one its node declares; a name no
node declares (a misspelt `-p`) and a bad `scenario` are refused at the start, exit 2, one line naming
the value (issue 33)."""
from __future__ import annotations

import importlib
import subprocess

import pytest
import yaml
from rclpy.parameter import Parameter

from intarder_ros.exit_codes import ExitCode
from intarder_ros.graph.processes import node_command, ros_env
from intarder_ros.paths import config_dir

NODES = {"retarder_plant": "RetarderPlant", "vehicle_dynamics": "VehicleDynamics",
         "bremsomatic_controller": "BremsomaticController", "cooling_system": "CoolingSystem",
         "can_gateway": "CanGateway", "test_harness": "TestHarness"}
SCENARIO_NODES = ("retarder_plant", "vehicle_dynamics", "bremsomatic_controller", "cooling_system",
                  "can_gateway")


def flat_keys(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        name = f"{prefix}{k}"
        out |= flat_keys(v, name + ".") if isinstance(v, dict) else {name}
    return out


def declared_names(name: str, ctx, tmp_path) -> set[str]:
    """The parameter names the node `name` declares, built in this process with no parameter file."""
    cls = getattr(importlib.import_module(f"intarder_ros.nodes.{name}"), NODES[name])
    overrides = [Parameter("use_sim_time", value=True)]
    if name == "test_harness":
        overrides += [Parameter("scenario", value="bench_descent_60s"),
                      Parameter("output_dir", value=str(tmp_path / "harness"))]
    node = cls(context=ctx, parameter_overrides=overrides)
    try:
        return set(node.list_parameters([], 0).names)
    finally:
        node.destroy_node()


@pytest.mark.parametrize("name", sorted(NODES))
def test_every_key_of_a_shipped_parameter_file_is_declared_by_its_node(name, ros_context, tmp_path):
    path = config_dir() / f"{name}.param.yaml"
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == [name], f"{path.name}: one section, named after its node"
    keys = flat_keys(doc[name]["ros__parameters"])
    assert keys, path.name
    undeclared = keys - declared_names(name, ros_context, tmp_path)
    assert not undeclared, f"{path.name} sets {sorted(undeclared)}, which {name} does not declare"


def run_node(name: str, params: dict) -> subprocess.CompletedProcess:
    return subprocess.run(node_command(name, params), env=ros_env(), capture_output=True, text=True,
                          timeout=60)


def one_error_line(r: subprocess.CompletedProcess) -> str:
    out = (r.stdout + r.stderr).strip()
    assert r.returncode == ExitCode.BAD_INPUT, out
    assert "Traceback" not in out, out
    lines = out.splitlines()
    assert len(lines) == 1, out
    return lines[0]


def test_a_misspelt_parameter_is_refused_naming_the_close_match():
    line = one_error_line(run_node("retarder_plant", {"use_sim_time": True, "model.shape_factorr": 0.03}))
    assert "'model.shape_factorr'" in line and "did you mean model.shape_factor" in line, line


def test_the_parameters_rclpy_declares_are_not_unknown():
    r = subprocess.run(node_command("retarder_plant", {"use_sim_time": True, "start_type_description_service": False,
                                                       "qos_overrides./diagnostics.publisher.depth": 5,
                                                       "model.shape_factorr": 0.03}),
                       env=ros_env(), capture_output=True, text=True, timeout=60)
    line = one_error_line(r)
    assert "use_sim_time" not in line and "start_type_description_service" not in line and "qos_overrides" not in line


@pytest.mark.parametrize("name", SCENARIO_NODES)
def test_every_node_refuses_an_unknown_scenario_the_same_way(name):
    line = one_error_line(run_node(name, {"use_sim_time": True, "scenario": "nope"}))
    assert "scenario 'nope' not found" in line and "mountain_sine" in line, line


def test_the_live_view_refuses_a_misspelt_parameter_too():
    r = subprocess.run(node_command("live_view", {"portt": 8799}), env=ros_env(), capture_output=True, text=True,
                       timeout=60)
    line = one_error_line(r)
    assert line.startswith("live_view: error: unknown parameter 'portt' (did you mean port?)"), line


def test_a_containers_process_wide_parameter_is_for_the_node_that_declares_it(tmp_path):
    """`intarder_container --nodes ... --ros-args -p NAME:=V` addresses every composed node: a name one of them
    declares (cooling_system's checkpoint_file) is no error for the other; a name none declares is refused."""
    import sys
    import time

    from helpers.rosutil import domain

    base = [sys.executable, "-m", "intarder_ros.runtime.container", "--nodes", "retarder_plant", "cooling_system",
            "--ros-args", "-p", "use_sim_time:=true"]
    env = ros_env(domain())
    bad = subprocess.run(base + ["-p", "checkpoint_fil:=x"], env=env, capture_output=True, text=True, timeout=90)
    assert bad.returncode == ExitCode.BAD_INPUT and "unknown parameter 'checkpoint_fil'" in bad.stdout + bad.stderr
    good = subprocess.Popen(base + ["-p", f"checkpoint_file:={tmp_path / 'c.ckpt'}"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(8.0)  # built and spinning (a refusal ends it within the build, about 3 s here)
        assert good.poll() is None, good.stdout.read()
    finally:
        good.send_signal(2)
        out = good.communicate(timeout=30)[0]
    assert "unknown parameter" not in out, out
