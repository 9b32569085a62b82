"""doc/parameters.md: the facts the parameter sources cite, and the generated table (issue 14)."""
import re
from pathlib import Path

from intarder_ros import readme
from intarder_ros.models import parameter_set
from intarder_ros.models.params import describe

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "doc" / "parameters.md"


def _sources():
    return [(f"{name}.{d['name']}", d["source"]) for name, (_, _, cls) in parameter_set.SECTIONS.items()
            for d in describe(cls)]


def test_generated_parameter_table_is_current():
    text = DOC.read_text()
    assert "<!-- params:begin -->" in text and "<!-- params:end -->" in text
    assert readme.render(text, only=("params",)) == text, \
        "doc/parameters.md table is stale: run `intarder params --markdown --write`"


def test_table_lists_every_parameter():
    table = DOC.read_text().split("<!-- params:begin -->")[1]
    for qualified, _ in _sources():
        assert f"| `{qualified.split('.', 1)[1]}` |" in table, qualified


def test_every_cited_section_exists():
    headings = set(re.findall(r"^## §(\d+) ", DOC.read_text(), re.M))
    cited = {}
    for qualified, source in _sources():
        assert "PARAMETER_FACTS" not in source, (qualified, source)
        for n in re.findall(r"doc/parameters\.md §(\d+)", source):
            cited.setdefault(n, qualified)
    assert cited, "no parameter cites doc/parameters.md"
    missing = {n: q for n, q in cited.items() if n not in headings}
    assert not missing, f"sections cited but not in doc/parameters.md: {missing}"


def test_write_option_updates_a_file(tmp_path, capsys):
    from intarder_ros.cli import main

    stale = tmp_path / "p.md"
    stale.write_text("# x\n<!-- params:begin -->\nold\n<!-- params:end -->\n")
    assert main(["params", "--markdown", "--write", str(stale)]) == 0
    text = stale.read_text()
    assert "\nold\n" not in text and "| `step_up_ratio` |" in text
    assert readme.render(text, only=("params",)) == text
