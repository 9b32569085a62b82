"""Node parameters as given: rclpy silently drops an override (`-p NAME:=...`, a parameter file) of a
name no node declares, so a misspelt `-p model.shape_factorr:=0.03` ran with the default. Here such an
override is refused at the node's start (refuse_unknown_parameters; GraphNode's metaclass calls it once
the whole __init__ has declared its parameters): a ValueError naming it and the close matches, which
runner.run_nodes turns into one line and exit 2.
"""
from __future__ import annotations

import difflib

from rclpy.node import Node

#: parameters rclpy itself declares (or reads) on every node: never "unknown"
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
RCLPY_PREFIXES = ("qos_overrides.",)


def refuse_unknown_parameters(node: Node, elsewhere: frozenset = frozenset()) -> None:
    """After a node declared its parameters: an override (`-p NAME:=...`, a parameter file) of a name it
    does not declare is a ValueError naming it and the close matches (rclpy would silently drop it).
    `elsewhere`: names another node of the process declares (a process-wide `--ros-args -p` addresses
    every node of a container: it is for them)."""
    declared = set(node._parameters)  # noqa: SLF001 (rclpy has no public list of the declared names)
    unknown = sorted(n for n in node._parameter_overrides if n not in declared  # noqa: SLF001
                     and n not in elsewhere and n not in RCLPY_PARAMETERS and not n.startswith(RCLPY_PREFIXES))
    if not unknown:
        return
    parts = []
    for name in unknown:
        close = difflib.get_close_matches(name, sorted(declared), n=3)
        parts.append(f"{name!r}" + (f" (did you mean {', '.join(close)}?)" if close else ""))
    raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {'; '.join(parts)}: "
                     f"{node.get_name()} declares no such name (`ros2 param list` shows the valid ones)")


class ParametersChecked(type):
    """The metaclass of GraphNode (every node of the graph): once a node's whole
    __init__ (its subclass's too) has declared its parameters, refuse the overrides of names it does
    not declare (refuse_unknown_parameters)."""

    def __call__(cls, *args, **kwargs):
        node = super().__call__(*args, **kwargs)
        if node.process.parameter_checks is not None:  # runner.run_nodes checks its nodes together
            node.process.parameter_checks.append(node)
            return node
        try:
            refuse_unknown_parameters(node)
        except ValueError:
            node.destroy_node()
            raise
        return node


def refuse_unknown_in_process(nodes: list) -> None:
    """The nodes of one process (runner.run_nodes, once all are built): each refuses the overrides of
    names that no node of the process declares."""
    declared = {id(n): frozenset(n._parameters) for n in nodes}  # noqa: SLF001
    for n in nodes:
        refuse_unknown_parameters(n, frozenset().union(*(d for k, d in declared.items() if k != id(n))))
