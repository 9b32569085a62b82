"""The model parameters as a user reads them, beside the parameters they describe (models/).

- `parameter_table_markdown`: the table of doc/parameters.md (value, unit, valid range,
  source for every parameter; `python -m intarder_ros.readme` writes it);
- `parameter_lines`: `intarder params`, one line per parameter under the name a sweep
  axis takes (`params.MODEL.NAME`).
Only models/ below it: the CLI and the docs generator both use it.
"""
from __future__ import annotations

from .models import parameter_set
from .models.params import describe


def _range(d: dict) -> str:
    return f"valid {d['lo']:g} .. {d['hi']:g}"


def parameter_lines(ps) -> str:
    """`intarder params`: per model its file, then each parameter as a sweep names it, value, unit, range, source."""
    lines = ["# NAME (as a sweep axis takes it: params.MODEL.NAME, or params.NAME where unique) = value [unit], "
             "valid range  (source)"]
    for name, (node, key, cls) in parameter_set.SECTIONS.items():
        obj = getattr(ps, name)
        lines.append(f"# {name}: config/{node}.param.yaml, section {key}:")
        for d in describe(cls):
            v = getattr(obj, d["name"])
            table = isinstance(v, tuple)
            val = "[" + ", ".join(f"{x:g}" for x in v) + "]" if table else f"{v:g}"
            note = ", a table: not sweepable" if table else ""
            lines.append(f"params.{name}.{d['name']} = {val} [{d['unit']}], {_range(d)}{note}  ({d['source']})")
    return "\n".join(lines) + "\n"


def parameter_table_markdown(ps) -> str:
    """doc/parameters.md's table: value, unit, valid range, source for every model parameter."""
    lines = []
    for name, (node, key, cls) in parameter_set.SECTIONS.items():
        obj = getattr(ps, name)
        lines.append(f"\n**{name}** (`config/{node}.param.yaml`, `{key}:`)\n")
        lines.append("| parameter | value | unit | valid range | source |")
        lines.append("|---|---|---|---|---|")
        for d in describe(cls):
            v = getattr(obj, d["name"])
            val = ", ".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"
            lines.append(f"| `{d['name']}` | {val} | {d['unit']} | {d['lo']:g} .. {d['hi']:g} | {d['source']} |")
    return "\n".join(lines)
