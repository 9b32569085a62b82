"""The package's import arrows (issues 14 and 20): no import cycles, no arrow back up,
models/ free of sim/, nodes/ and ROS (it may use units and paths, which finds the
parameter files).

Two graphs: the module-level one (what runs at import time), and the whole one, which
also counts imports inside functions (lazy ones: they still tie the two modules
together). In the whole graph there is no cycle either, and every arrow points to the
same or a lower layer (LAYERS). A command is registered by the layer that owns its work
(`bench can` by graph/, `bag play` and `bag preview` by live/, `params` by readme.py, `bag
record` by the top-level `cli.py`), so no command module reaches up either."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "intarder_ros"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _top_level_imports(tree: ast.Module):
    """Import statements run at import time: module body, also under if/try (not TYPE_CHECKING)."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If) and "TYPE_CHECKING" not in ast.unparse(node.test):
            todo += node.body + node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body]


def _all_imports(tree: ast.Module):
    """Every import statement, at module level or inside a function or class."""
    return (n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)))


def import_graph(modules: dict[str, str], lazy: bool = False) -> dict[str, set[str]]:
    """module name -> package modules it imports (modules: name -> source); lazy: also inside functions."""
    graph = {}
    for name, src in modules.items():
        is_pkg = src.startswith("#pkg\n")
        base = name.split(".") if is_pkg else name.split(".")[:-1]
        deps = set()
        for node in (_all_imports if lazy else _top_level_imports)(ast.parse(src)):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                stem = base[:len(base) - node.level + 1] if node.level else []
                mod = ".".join(stem + ([node.module] if node.module else []))
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state = [], {}

    def visit(n, stack):
        state[n] = 1
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                found.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return found


def package_graph(lazy: bool = False) -> dict[str, set[str]]:
    modules = {}
    for path in PKG.rglob("*.py"):
        src = path.read_text()
        modules[_module_name(path)] = ("#pkg\n" + src) if path.name == "__init__.py" else src
    return import_graph(modules, lazy)


# the layers, low to high, by the first name under intarder_ros (anything not named: 0, the base:
# units, paths, bounds, yamlfile, the package itself); an arrow may point level or down
LAYERS = {
    "models": 1,  # the physics
    "sim": 2, "topics": 2, "param_table": 2,  # the engine; the models described for the outside
    "sweep": 3, "analysis": 3, "bags": 3, "can": 3,  # what runs the engine or reads its results
    "compare": 3,  # a run against a reference run (reads run folders and bags)
    "fmi": 3,  # the models as FMUs, and the FMU importer (it names its variables by the topics, with bags/ units)
    "live": 4,  # the live view's server, channels and bag replay (it reads bags; the node and the graph use it)
    "runtime": 5,  # the node framework and the 1 kHz loop (rclpy)
    "nodes": 6,  # the ROS nodes (and their helpers)
    "graph": 7,  # starting and supervising a graph run, its benchmarks
    "cli": 8, "readme": 8,  # the `intarder` entry and the docs generator
}


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.get(parts[1], 0) if len(parts) > 1 else 0


def upward_arrows(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{m} -> {d}" for m, deps in graph.items() for d in deps if layer(d) > layer(m))


def test_no_import_cycles():
    assert cycles(package_graph()) == []


def test_no_import_cycles_through_lazy_imports_either():
    """readme <-> sim.cli and sweep.cases <-> sweep.spec were such circles (issue 20)."""
    assert cycles(package_graph(lazy=True)) == []


def test_no_arrow_back_up():
    """bags.cli -> nodes.bag_recorder and sim.cli -> readme were such arrows (issue 20), bags.cli -> live
    (`bag play --live`, `bag preview`) one too (issue 30)."""
    assert upward_arrows(package_graph(lazy=True)) == []


def test_every_package_folder_has_a_layer():
    folders = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders <= set(LAYERS), folders - set(LAYERS)


def test_nothing_below_the_graph_imports_the_nodes_or_the_graph_at_import_time():
    """runtime/ may not know the nodes (the container finds them by name); the layers below, no rclpy graph."""
    above = ("intarder_ros.nodes", "intarder_ros.graph")
    up = {m: sorted(d for d in deps if d.startswith(above))
          for m, deps in package_graph().items() if not m.startswith(above) and layer(m) < layer("intarder_ros.graph")}
    assert not {m: d for m, d in up.items() if d}


def test_runtime_never_imports_a_node_even_lazily():
    up = {m: sorted(d for d in deps if d.startswith(("intarder_ros.nodes", "intarder_ros.graph")))
          for m, deps in package_graph(lazy=True).items() if m.startswith("intarder_ros.runtime")}
    assert not {m: d for m, d in up.items() if d}


def test_every_folder_says_what_it_holds_and_may_import():
    folders = sorted(p.parent.relative_to(PKG).as_posix() for p in PKG.rglob("__init__.py") if p.parent != PKG)
    assert {"runtime", "nodes", "nodes/gateway", "nodes/harness", "graph", "graph/bench"} <= set(folders)
    for folder in folders:
        doc = ast.get_docstring(ast.parse((PKG / folder / "__init__.py").read_text())) or ""
        assert "May import" in doc, folder


def test_models_depend_only_on_models_units_and_paths():
    graph = package_graph()
    bad = {m: sorted(d for d in deps if not d.startswith(("intarder_ros.models", "intarder_ros.units", "intarder_ros.paths")))
           for m, deps in graph.items() if m.startswith("intarder_ros.models")}
    assert not {m: d for m, d in bad.items() if d}


def test_the_checks_see_a_cycle_and_an_upward_arrow():
    g = import_graph({"p.a": "from . import b\n", "p.b": "from .a import x\n", "p.c": "def f():\n    from . import a\n"})
    assert cycles(g) == [["p.a", "p.b", "p.a"]]
    assert g["p.c"] == set()  # lazy: not an arrow
    g = import_graph({"intarder_ros.bags.cli": "from intarder_ros.nodes.bag_recorder import run\n",
                      "intarder_ros.nodes.bag_recorder": ""})
    assert g["intarder_ros.bags.cli"] == {"intarder_ros.nodes.bag_recorder"}
    assert upward_arrows(g) == ["intarder_ros.bags.cli -> intarder_ros.nodes.bag_recorder"]
    lazy = {"p.a": "def f():\n    from . import b\n", "p.b": "def g():\n    from .a import x\n"}
    assert cycles(import_graph(lazy)) == [] and cycles(import_graph(lazy, lazy=True)) == [["p.a", "p.b", "p.a"]]
    up = import_graph({"intarder_ros.sim.cli": "def f():\n    from .. import readme\n", "intarder_ros.readme": ""},
                      lazy=True)
    assert upward_arrows(up) == ["intarder_ros.sim.cli -> intarder_ros.readme"]
    live = import_graph({"intarder_ros.bags.cli": "def f():\n    from intarder_ros.live.replay import serve_bag\n",
                         "intarder_ros.live.replay": "from ..bags.reader import open_bag\n",
                         "intarder_ros.bags.reader": ""}, lazy=True)
    assert upward_arrows(live) == ["intarder_ros.bags.cli -> intarder_ros.live.replay"]


def test_models_never_import_ros():
    hits = [p.name for p in (PKG / "models").rglob("*.py") if any(
        (isinstance(n, ast.Import) and any(a.name.split(".")[0] == "rclpy" for a in n.names))
        or (isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] == "rclpy")
        for n in ast.walk(ast.parse(p.read_text())))]
    assert hits == []
