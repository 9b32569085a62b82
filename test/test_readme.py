"""The README's generated tables match the code; its two commands exist; CI runs the test one."""
import re
from pathlib import Path

from intarder_ros.readme import render

ROOT = Path(__file__).resolve().parents[1]


def test_generated_sections_are_up_to_date():
    from intarder_ros.readme import GENERATED

    for name in GENERATED:
        text = (ROOT / name).read_text()
        assert render(text) == text, f"{name}: tables are stale: run `python -m intarder_ros.readme`"
    assert "<!-- layouts:begin -->" in (ROOT / "doc" / "graph.md").read_text()


def test_readme_is_a_front_door():
    """Under about 250 lines, linking the pages that hold the detail."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 260, len(text.splitlines())
    for page in ("doc/graph.md", "doc/realtime.md", "doc/faults.md", "doc/can.md", "doc/bags.md",
                 "doc/scenarios.md", "doc/sweeps.md", "benchmarks/RESULTS.md"):
        assert page in text, page
        assert (ROOT / page).is_file(), page


def test_two_setup_commands_and_ci():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Set-up: two commands.*?```bash\n(.*?)```", text, re.S).group(1)
    cmds = [ln.split("#")[0].strip() for ln in block.strip().splitlines()]
    assert cmds == ["bash scripts/demo", "bash scripts/test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "bash scripts/test" in ci
    for script in ("scripts/demo", "scripts/test"):
        assert (ROOT / script).is_file()
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in (ROOT / "scripts" / "env.sh").read_text()


def test_no_machine_paths_in_tracked_text():
    import subprocess

    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    for f in files:
        p = ROOT / f
        if p.suffix in (".py", ".md", ".yaml", ".xml", ".cfg", ".dbc", "") and p.is_file():
            t = p.read_text(errors="replace")
            for bad in ("/" + "work" + "/", "/" + "root" + "/"):  # built here so this file passes itself
                assert bad not in t, f
