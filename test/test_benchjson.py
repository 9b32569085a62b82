"""One writer of benchmark figures (issue 20 item 4): benchjson.write_bench_json."""
import json
import re
from pathlib import Path

from intarder_ros.benchjson import write_bench_json

ROOT = Path(__file__).resolve().parents[1]
# call sites not switched, each with the reason (none)
NOT_YET: dict = {}


def benchmark_files():
    """The benchmarks and the CLI modules that run them."""
    pkg = ROOT / "intarder_ros"
    return sorted({*pkg.rglob("*bench*.py"), *pkg.rglob("floor.py"), *pkg.rglob("cli.py"),
                   *(ROOT / "benchmarks").glob("*.py")})


def test_writes_indented_json_and_makes_the_folder(tmp_path, capsys):
    path = write_bench_json({"a": 1.5, "b": [1, 2]}, tmp_path / "new" / "bench.json")
    assert path.read_text(encoding="utf-8") == json.dumps({"a": 1.5, "b": [1, 2]}, indent=2) + "\n"
    assert capsys.readouterr().out == ""
    write_bench_json({"a": 2}, path, echo=True)
    assert capsys.readouterr().out == json.dumps({"a": 2}, indent=2) + f"\nwrote {path}\n"


def test_no_benchmark_writes_its_json_by_hand():
    by_hand = re.compile(r"write_text\(json\.dumps\(")
    found = sorted(p.relative_to(ROOT).as_posix() for p in benchmark_files() if by_hand.search(p.read_text()))
    assert found == sorted(NOT_YET), found
