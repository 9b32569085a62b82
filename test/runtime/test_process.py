"""What the nodes of one process share lives in one object the process makes (issue 30, item 6), a
node's health is a state the logic reads (item 2), and the real-time settings reach the container
one way only, its flags (item 2)."""
from __future__ import annotations

import ast
import signal
from pathlib import Path

import pytest

from intarder_ros.runtime import container, cost_split, realtime_settings, runner
from intarder_ros.runtime.graph_node import ERROR, OK, WARN, Condition, Health
from intarder_ros.runtime.intra_process import ALONE, Manager
from intarder_ros.runtime.process import NodeProcess

RUNTIME = Path(__file__).resolve().parents[2] / "intarder_ros" / "runtime"


class _Node:
    """Health needs only a logger and a name."""

    def get_logger(self):
        import logging

        return logging.getLogger("test")

    def get_name(self):
        return "n"


def test_two_processes_share_nothing():
    a, b = NodeProcess(), NodeProcess()
    assert a.account is not b.account and a.granted is not b.granted
    assert a.intra is None and a.intra_status == ALONE and a.accounting


def test_accounting_off_reaches_the_in_process_manager_too():
    """Sim time switches the cost split off for the whole process: the deliveries' account with it."""
    mgr = Manager()
    p = NodeProcess(intra=mgr)
    assert mgr.account is p.account
    p.accounting_off()
    assert isinstance(p.account, cost_split.Off) and mgr.account is p.account and not p.accounting


def test_no_module_of_the_runtime_keeps_process_state_in_a_global():
    """No `global` statement in runtime/: a container's manager, account, granted settings and stop
    are the NodeProcess's (intra._manager, costs.ACCOUNT, realtime._granted and ModelNode.stop_hook were).
    The one global left is the system clock's offset from the monotonic clock: a fact of the machine,
    the same for every container."""
    found = [f"{p.name}:{', '.join(n.names)}" for p in sorted(RUNTIME.glob("*.py"))
             for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.Global)]
    assert found == ["period_stats.py:_offset_ns"]


def test_health_is_a_state_the_loop_clears_only_where_it_set_it():
    h = Health(_Node())
    h.set(Condition.STALE_INPUT, ERROR, "stale input: /x, reworded any way we like")
    h.clear(Condition.WAITING_FOR_INPUTS)
    assert h.condition is Condition.STALE_INPUT and h.level == ERROR
    h.clear(Condition.WAITING_FOR_INPUTS, Condition.STALE_INPUT)
    assert (h.condition, h.level, h.message) == (Condition.OK, OK, "ok")
    # a message a node sets itself (an overspeed) is its own: the loop's clearing leaves it, whatever its words
    h.set(Condition.NODE, WARN, "waiting for inputs: worded like the loop's, but the node's own")
    h.clear(Condition.WAITING_FOR_INPUTS, Condition.STALE_INPUT, Condition.PACER_SILENT)
    assert h.level == WARN and h.condition is Condition.NODE
    with pytest.raises(AttributeError):  # set() is the one way in: no message without its state
        h.message = "ok"


def test_no_node_decides_anything_by_a_health_message():
    """`health.message.startswith(...)` decided what the loop (and the harness's watchdog) cleared:
    rewording a log line changed behaviour."""
    files = sorted(RUNTIME.glob("*.py")) + sorted((RUNTIME.parent / "nodes").rglob("*.py"))
    found = [f"{p.name}:{n.lineno}" for p in files
             for n in ast.walk(ast.parse(p.read_text()))
             if isinstance(n, ast.Attribute) and n.attr == "message" and "health" in ast.unparse(n.value)
             and isinstance(getattr(n, "ctx", None), ast.Load) and _in_a_test(p, n)]
    assert found == []


def _in_a_test(path: Path, node: ast.Attribute) -> bool:
    """Whether the read of health.message is part of a comparison or a call (a decision), not a log line."""
    tree = ast.parse(path.read_text())
    for parent in ast.walk(tree):
        if isinstance(parent, (ast.Compare, ast.If, ast.IfExp)) or (
                isinstance(parent, ast.Call) and isinstance(parent.func, ast.Attribute)
                and parent.func.attr in ("startswith", "endswith", "find", "index")):
            target = (parent.func.value if isinstance(parent, ast.Call) else
                      parent.test if isinstance(parent, (ast.If, ast.IfExp)) else parent)
            if any(c is node or (isinstance(c, ast.Attribute) and ast.dump(c) == ast.dump(node))
                   for c in ast.walk(target)):
                return True
    return False


def test_the_message_check_sees_a_decision_by_text(tmp_path):
    src = "def f(self):\n    if self.health.message.startswith('waiting'):\n        pass\n"
    (tmp_path / "m.py").write_text(src)
    tree = ast.parse(src)
    node = next(n for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "message")
    assert _in_a_test(tmp_path / "m.py", node)


def test_run_nodes_never_reads_the_real_time_settings_from_the_environment(monkeypatch):
    """The container's nodes take the settings it hands in (its flags): an INTARDER_RT_PRIORITY left in
    the environment changes nothing; a node started alone (runner.run) reads the environment."""
    seen = []

    def apply(**kw):  # what run_nodes asks for; then it stops, before rclpy.init and its signal handlers
        seen.append(kw)
        raise ValueError("stop here")  # (in this test process: no handler or rclpy context may stay behind)

    monkeypatch.setattr(realtime_settings, "apply", apply)
    monkeypatch.setenv(realtime_settings.ENV_PRIORITY, "50")
    before = signal.getsignal(signal.SIGINT)
    assert runner.run_nodes([NodeProcess], args=["x"]) == 2
    assert seen == [{}]
    seen.clear()
    assert runner.run(NodeProcess, args=["x"]) == 2
    assert seen == [{"rt_priority": 50}]
    assert signal.getsignal(signal.SIGINT) is before


def test_the_container_hands_its_flags_and_its_delivery_choice_to_run_nodes(monkeypatch):
    got = {}
    monkeypatch.setattr(container, "run_nodes", lambda fs, args, settings, process: got.update(
        settings=settings, process=process) or 0)
    monkeypatch.setenv(realtime_settings.ENV_CPUS, "0")
    assert container.main(["intarder_container", "--nodes", "retarder_plant", "--dds-only", "--rt-priority", "7"]) == 0
    assert got["settings"] == {"rt_priority": 7, "cpus": None, "lock_memory": False}
    assert got["process"].intra is None and "--dds-only" in got["process"].intra_status


@pytest.mark.parametrize("text", ["1", "0,1", "0-1"])
def test_cpu_lists_parse(text):
    assert realtime_settings.parse_cpus(text) <= {0, 1}
