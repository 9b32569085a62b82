"""The launch file (not runnable here: no launch_ros on PyPI) matches the package.

Parsed, not executed: its node list must be the package's node executables
(setup.py console scripts) and each node's parameter file must exist in config/.
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _literal(tree, name):
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{name} not found")


def test_launch_nodes_match_executables_and_config():
    tree = ast.parse((ROOT / "launch" / "intarder_hil.launch.py").read_text())
    launch_nodes = [n for n, _ in _literal(tree, "NODES")]
    setup_nodes = _literal(ast.parse((ROOT / "setup.py").read_text()), "NODES")
    # listeners, and the fmu_node (started with a mapping: intarder graph --fmu), not in the HIL launch
    model_and_bus = set(setup_nodes) - {"bag_recorder", "live_view", "fmu_node"}
    assert set(launch_nodes) == model_and_bus
    for name in launch_nodes:
        assert (ROOT / "config" / f"{name}.param.yaml").is_file(), name
        assert (ROOT / "intarder_ros" / "nodes" / f"{name}.py").is_file(), name
    # every node file has the Jazzy-style main the console script points at
    for name in setup_nodes:
        src = (ROOT / "intarder_ros" / "nodes" / f"{name}.py").read_text()
        assert "def main(" in src, name


def test_launch_uses_package_share_and_param_files():
    src = (ROOT / "launch" / "intarder_hil.launch.py").read_text()
    assert "get_package_share_directory(PACKAGE)" in src
    assert 'f"{name}.param.yaml"' in src
    setup = (ROOT / "setup.py").read_text()
    assert 'glob("launch/*.launch.py")' in setup


def test_param_files_parse_for_their_node():
    import yaml

    for f in (ROOT / "config").glob("*.param.yaml"):
        doc = yaml.safe_load(f.read_text())
        assert list(doc) == [f.name.replace(".param.yaml", "")], f.name
        assert "ros__parameters" in doc[list(doc)[0]]


def test_compose_option_hosts_model_nodes_in_the_container():
    from intarder_ros.runtime import container

    src = (ROOT / "launch" / "intarder_hil.launch.py").read_text()
    tree = ast.parse(src)
    composed = _literal(tree, "COMPOSED")
    launch_nodes = [n for n, _ in _literal(tree, "NODES")]
    assert set(composed) <= set(launch_nodes) and set(composed) <= set(container.NODES)
    assert 'executable="intarder_container"' in src
    assert 'DeclareLaunchArgument("compose"' in src
    setup = (ROOT / "setup.py").read_text()
    assert "intarder_container = {package_name}.runtime.container:main" in setup
    for name in composed:  # each composed node's class takes the container's per-node arguments
        src_node = (ROOT / "intarder_ros" / "nodes" / f"{name}.py").read_text()
        assert "def __init__(self, **node_kwargs)" in src_node, name
