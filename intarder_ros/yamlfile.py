"""Reading the user's YAML files (scenarios, sweeps) with messages that name the file and line.

- `read(path, error)`: the document of one file; every problem (cannot read, not UTF-8,
  a YAML syntax error, a key given twice) is one `error(...)` line naming the file and,
  from PyYAML's marks, the line and the key it is in;
- `key_line(text, key)`: the line of a dotted key (`vehicle.mass_kg`, `commands[1].lever_pct`,
  `axes.vehicle.mass_kg`: a mapping key may itself hold dots), from the composed node tree;
- `locate(path, text, message)`: "FILE: line N: message" for a validation message that
  starts with the key it is about (as every ScenarioError and SweepError does).
No package imports: scenarios and sweeps both use it.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

MAX_FILE_BYTES = 1_000_000  # a scenario or sweep is a few hundred bytes; anything this big is not one


def short(value, n: int = 60) -> str:
    """repr() of a user value, cut to one short line."""
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


class UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a mapping key given twice (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:  # unhashable key: SafeLoader reports it below
                    continue
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {short(key)} (first given on line {first.start_mark.line + 1})",
                        key_node.start_mark)
        return super().construct_mapping(node, deep)


def read_text(path: Path, error: type[Exception], what: str) -> str:
    """The file's text; `error` (one line naming the file) if it cannot be read as UTF-8."""
    try:
        if path.is_dir():
            raise error(f"{path}: is a folder, not a {what} file")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise error(f"{path}: {size} bytes is too large for a {what} file (limit {MAX_FILE_BYTES})")
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start} cannot be decoded); "
                    f"save the {what} as UTF-8 YAML") from None


def parse_text(text: str, path: Path, error: type[Exception]):
    """The YAML document of `text` (read from `path`); `error` naming file, line and key if it is not YAML."""
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = "" if mark is None else f" line {mark.line + 1}, column {mark.column + 1}"
        key = "" if mark is None else _key_path(text, mark.line)
        context = exc.context
        cm = exc.context_mark
        if context and cm is not None and mark is not None and cm.line != mark.line:
            context += f" (from line {cm.line + 1})"  # where the unclosed bracket or block began
        what = ", ".join(x for x in (context, exc.problem) if x)
        raise error(f"{path}:{where}{f' (in {key})' if key else ''}: not valid YAML: "
                    f"{' '.join(what.split())}") from None
    except yaml.reader.ReaderError as exc:  # a control character (binary junk that happens to be UTF-8)
        line = text.count("\n", 0, exc.position) + 1
        raise error(f"{path}: line {line}: not valid YAML: character #x{exc.character:04x} "
                    f"is not allowed in YAML text") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise error(f"{path}: not valid YAML: nested too deeply") from None


def read(path: Path, error: type[Exception], what: str):
    """(document, text) of a YAML file; every problem is one `error` line naming the file (and line)."""
    text = read_text(Path(path), error, what)
    return parse_text(text, Path(path), error), text


_KEY_RE = re.compile(r"^(\s*)(?:-\s+)*([^\s#:\[\]{},&*!|>'\"%@`-][^:#]*?)\s*:(?:\s|$)")


def _key_path(text: str, line: int) -> str:
    """The dotted key path at a 0-based line of a block-style YAML text (best effort, for messages)."""
    lines = text.splitlines()
    if not lines:
        return ""
    path: list[str] = []
    indent = None
    for i in range(min(line, len(lines) - 1), -1, -1):
        m = _KEY_RE.match(lines[i])
        if m is None:
            continue
        ind = len(m.group(1))
        if indent is None or ind < indent:
            path.insert(0, m.group(2).strip())
            indent = ind
            if ind == 0:
                break
    return ".".join(path)


_INDEX = re.compile(r"^\[(\d+)\]")


def _step(node, rest: str):
    """One step down the node tree along `rest`: (child node, its line, what is left) or None."""
    m = _INDEX.match(rest)
    if m and isinstance(node, yaml.SequenceNode):
        i = int(m.group(1))
        if i >= len(node.value):
            return None
        item = node.value[i]
        return item, item.start_mark.line + 1, rest[m.end():].lstrip(".")
    if not isinstance(node, yaml.MappingNode):
        return None
    best = None
    for key_node, value in node.value:
        k = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
        if not isinstance(k, str) or not k:
            continue
        if rest == k or rest.startswith((k + ".", k + "[")):
            if best is None or len(k) > len(best[0]):
                best = (k, key_node, value)
    if best is None:
        return None
    k, key_node, value = best
    return value, key_node.start_mark.line + 1, rest[len(k):].lstrip(".")


def _walk(text: str, key: str) -> tuple[int | None, bool]:
    """(line of the deepest part of `key` found, whether all of it was found)."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except (yaml.YAMLError, RecursionError):
        return None, False
    line, rest = None, key
    while node is not None and rest:
        step = _step(node, rest)
        if step is None:
            break
        node, line, rest = step
    return line, not rest


def key_line(text: str, key: str) -> int | None:
    """1-based line of the dotted `key` in a YAML text, or of its deepest part that is there; None if none is."""
    return _walk(text, key)[0]


_LEADING_KEY = re.compile(r"^([A-Za-z_][\w.\[\]*-]*)(?=(?: =|:|\s\())")
_UNKNOWN = re.compile(r"unknown key(?:\(s\))? \[?'([^']+)'")
_ROOTS = ("scenario", "sweep")


def message_keys(message: str) -> list[str]:
    """The dotted keys a validation message is about, most specific first ("axes.x: unknown key(s) ['y']")."""
    m = _LEADING_KEY.match(message)
    if not m:
        return []
    key = m.group(1)
    keys = [] if key in _ROOTS else [key]
    u = _UNKNOWN.search(message)
    if u:
        keys.insert(0, u.group(1) if key in _ROOTS else f"{key}.{u.group(1)}")
    return keys


def locate(path: Path, text: str, message: str, prefixes: tuple = ("",)) -> str:
    """`FILE: line N: message` for the message's key (tried under each prefix; a whole match first), else `FILE: message`."""
    partial = None
    for key in message_keys(message):
        for prefix in prefixes:
            line, whole = _walk(text, prefix + key)
            if whole and line is not None:
                return f"{path}: line {line}: {message}"
            partial = partial or line
    return f"{path}: {f'line {partial}: ' if partial else ''}{message}"
