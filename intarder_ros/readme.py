"""Generated sections of the README, doc/graph.md and doc/parameters.md (topic table, layouts, parameter table).

`python -m intarder_ros.readme` rewrites them in place (in both files); tests
check both are up to date, so the tables cannot drift from the code. The
`intarder params` command is here too: it prints the parameter table, and
`--write` rewrites the one in a Markdown file (this module's work).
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


def cmd_params(args) -> int:
    """`intarder params`: every model parameter with unit and source; --markdown as the docs' table,
    --write: rewrite the table of a Markdown file (update_parameter_table)."""
    from .exit_codes import ExitCode
    from .models import parameter_set
    from .param_table import parameter_lines, parameter_table_markdown

    ps = parameter_set.load()
    if args.write:
        try:
            path = update_parameter_table(args.write if isinstance(args.write, str) else None)
        except FileNotFoundError as exc:
            print(f"intarder: error: params --write: {exc}", file=sys.stderr)
            return ExitCode.BAD_INPUT
        print(f"updated {path}")
        return ExitCode.OK
    if args.markdown:
        print(parameter_table_markdown(ps))
        return ExitCode.OK
    print(parameter_lines(ps), end="")
    return ExitCode.OK


def register(sub) -> None:
    p = sub.add_parser("params", help="list every model parameter with unit and source")
    p.add_argument("--markdown", action="store_true", help="as the Markdown table of the README and doc/parameters.md")
    p.add_argument("--write", nargs="?", const=True, metavar="FILE",
                   help="with --markdown: rewrite the table between the params markers of FILE "
                        "(default: doc/parameters.md of the source checkout)")
    p.set_defaults(func=cmd_params)


def main() -> int:
    for name in GENERATED:
        print(f"updated {update(ROOT / name)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
