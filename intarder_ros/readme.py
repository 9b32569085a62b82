"""Generated sections of the README, doc/graph.md and doc/parameters.md (topic table, layouts, parameter table).

`python -m intarder_ros.readme` rewrites them in place (in both files); tests
check both are up to date, so the tables cannot drift from the code.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PARAMETERS_DOC = ROOT / "doc" / "parameters.md"


def sections(bench_dir: Path | None = None) -> dict[str, str]:
    from . import topics
    from .models import parameter_set
    from .param_table import parameter_table_markdown

    out = {
        "topics": topics.markdown_table(),
        "layouts": topics.layouts_markdown(),
        "params": parameter_table_markdown(parameter_set.load()).strip(),
    }
    return out


def render(text: str, only=None) -> str:
    for name, body in sections().items():
        if only and name not in only:
            continue
        pat = re.compile(rf"(<!-- {name}:begin -->\n)(.*?)(<!-- {name}:end -->)", re.S)
        text = pat.sub(lambda m, body=body: m.group(1) + body + "\n" + m.group(3), text)
    return text


#: the files with generated sections (README.md and the pages it links to)
GENERATED = ("README.md", "doc/graph.md", "doc/parameters.md")


def update(path: Path, only=None) -> Path:
    """Rewrite the generated sections of one Markdown file in place."""
    path.write_text(render(path.read_text(), only=only))
    return path


def update_parameter_table(path: Path | None = None) -> Path:
    """Rewrite the parameter table of `path` (default: doc/parameters.md of this checkout).

    FileNotFoundError when there is no such file (an installed package has no doc/)."""
    path = Path(path) if path is not None else PARAMETERS_DOC
    if not path.is_file():
        raise FileNotFoundError(f"no file {path} (a source checkout's doc/parameters.md)")
    return update(path, only=("params",))


def main() -> int:
    for name in GENERATED:
        print(f"updated {update(ROOT / name)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
