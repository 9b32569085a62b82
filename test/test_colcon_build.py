"""The package builds with colcon into the layout a real ROS 2 install uses (issue 14).

colcon-core and colcon-ros (the `test` extra) identify the checkout as a
`ros.ament_python` package and run its setup.py with setup.cfg's
install_scripts, without a ROS install: what `ros2 run intarder_ros <node>`
and `ros2 launch` need is then checked in the install tree.
"""
import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = "intarder_ros"


def _console_scripts() -> set[str]:
    """Script names setup.py declares: NODES plus the two extra entry points."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    nodes = next(ast.literal_eval(n.value) for n in tree.body
                 if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "NODES")
    return set(nodes) | {"intarder_container", "intarder"}


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")
    assert colcon, "colcon not installed: it is in the test extra (pip install -e .[test])"
    t = tmp_path_factory.mktemp("colcon")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_"))}
    proc = subprocess.run([colcon, "--log-base", str(t / "log"), "build", "--paths", str(ROOT),
                           "--build-base", str(t / "build"), "--install-base", str(t / "install")],
                          cwd=t, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Finished <<< intarder_ros" in proc.stdout, proc.stdout[-3000:]
    return t / "install" / PKG


def test_built_as_ament_python(install):
    # colcon-ros' ament_python task writes the ament prefix hook; a plain python build does not
    assert (install / "share" / PKG / "hook" / "ament_prefix_path.dsv").is_file()
    assert (install / "share" / "colcon-core" / "packages" / PKG).is_file()


def test_every_executable_in_lib_package(install):
    lib = install / "lib" / PKG
    found = {p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK)}
    expected = _console_scripts()
    assert expected <= found, f"missing in lib/{PKG}: {sorted(expected - found)}"
    assert not (install / "bin").exists() or not set(os.listdir(install / "bin")) & expected


def test_ament_index_and_share(install):
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / PKG).is_file()
    share = install / "share" / PKG
    assert (share / "package.xml").read_text() == (ROOT / "package.xml").read_text()
    for pattern in ("config/*.yaml", "config/*.dbc", "config/scenarios/*.yaml", "config/foxglove/*.json",
                    "launch/*.launch.py"):
        want = {p.name for p in ROOT.glob(pattern)}
        assert want, pattern
        assert want == {p.name for p in share.glob(pattern)}, pattern


def test_installed_command_runs_from_the_install_tree(install):
    site = next((install / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(install))
    out = subprocess.run([sys.executable, "-c", "import intarder_ros; print(intarder_ros.__file__)"],
                         cwd=install, env=env, capture_output=True, text=True, timeout=120)
    assert Path(out.stdout.strip()).is_relative_to(site), out.stdout + out.stderr
    run = subprocess.run([str(install / "lib" / PKG / "intarder"), "scenarios"], cwd=install, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    names = {line.split()[0] for line in run.stdout.splitlines() if line.strip()}
    assert names == {p.stem for p in (ROOT / "config" / "scenarios").glob("*.yaml")}
