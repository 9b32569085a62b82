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
    """At most 250 lines (issue 20 item 5), linking the pages that hold the detail."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250, len(text.splitlines())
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


def _scenario_rows(text: str) -> dict[str, str]:
    section = text[text.index("## Scenarios"):text.index("## The node graph")]
    return {m.group(1): m.group(0) for m in re.finditer(r"^\| `([a-z0-9_]+)` \|.*$", section, re.M)}


def test_18_bremsomatic_descent_figures_are_a_runs():
    """Issue 23 item 18: the limit cycle the README gives is what `intarder sim bremsomatic_descent` gives."""
    from intarder_ros.sim import engine, scenario

    row = _scenario_rows((ROOT / "README.md").read_text())["bremsomatic_descent"]
    m = re.search(r"([0-9.]+) km/h peak-to-peak, ([0-9.]+) s period", row)
    s = engine.run(scenario.load("bremsomatic_descent"), progress=False).summary
    assert m and (m.group(1), m.group(2)) == (f"{s['speed_oscillation_pp_kmh']:.2f}",
                                              f"{s['speed_oscillation_period_s']:.1f}"), (row, s)


def test_19_every_shipped_scenario_is_in_the_readme_table():
    from intarder_ros.paths import config_dir

    shipped = {p.stem for p in (config_dir() / "scenarios").glob("*.yaml")}
    assert set(_scenario_rows((ROOT / "README.md").read_text())) == shipped


def test_20_the_readme_dask_commands_stay_on_loopback():
    """Issue 23 item 20: every `dask scheduler` / `dask worker` line binds 127.0.0.1 (comms and HTTP)."""
    text = (ROOT / "README.md").read_text()
    lines = [ln for ln in text.splitlines() if re.match(r"\s*dask (scheduler|worker)\b", ln)]
    assert len(lines) == 2, lines
    for ln in lines:
        assert "--host 127.0.0.1" in ln and "--dashboard-address 127.0.0.1:0" in ln, ln
    assert "tcp://127.0.0.1:8786" in text and "listens on every interface" in " ".join(text.split())
