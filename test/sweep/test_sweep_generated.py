"""Generated sweep files (issue 23): random keys, values, designs and types, seeded and bounded.

Each run of `intarder sweep` either works (exit 0, or 1 when a case failed, with its summary)
or exits 2 with one line; never a traceback; and a failed run leaves an existing --out as it was.
"""
import hashlib
import random

import pytest
import yaml

from intarder_ros.cli import main
from intarder_ros.sweep import spec as spec_mod

SEED = 2323
N_SPECS = 36  # about 30 s on this 2-core machine

# valid axes and their values (grid / zip; {min, max} for the sampled designs)
GOOD_AXES = {"vehicle.mass_kg": ([30000, 45000, 60000], (20000, 60000)),
             "ambient.temperature_degC": ([0.0, 35.0], (-10, 40)),
             "initial.coolant_temperature_degC": ([70, 90], (60, 95)),
             "params.fan_on_degC": ([85, 95], (80, 95)),
             "commands[*].lever_pct": ([33, 100], None),
             "commands[0].controller": (["nonlinear", "linear"], None),
             "brakes.bremsomatic_engine_brake": ([False, True], None),
             "road.grade_scale": ([0.5, 1.0], (0.5, 1.5))}
BAD_KEYS = ["commands[9].lever_pct", "params.gear_ratios", "params.no_such_param", "params.pump_flow_gain_m3_per_rad",
            "weather.wind", "", "vehicle..mass_kg", "commands[x].lever_pct", 7, "params.", "name"]
SCALARS = [30000, 45000.0, 500000, -5, 0, 0.5, 1.5, 85, 95, 200, 100, 33, 50, "linear", "fuzzy",
           True, False, None, "1e5", "", float("nan"), [1, 2], {"a": 1}]
SAMPLED = ("lhs", "sobol", "morris")


def valid(rng: random.Random) -> dict:
    """A sweep that runs: 1-3 short cases per axis value, a fraction of a second each."""
    design = rng.choice(["grid"] * 4 + ["zip", "lhs", "sobol", "morris"])
    pool = [k for k, (_vals, rng_) in GOOD_AXES.items() if design not in SAMPLED or rng_]
    keys = rng.sample(pool, 2 if design in ("sobol", "morris") else rng.randint(1, 2))
    doc = {"base": rng.choice(["mountain_sine", "mountain_sine", "bremsomatic_descent"]), "design": design,
           "overrides": {"duration_s": rng.choice([0.5, 1.0, 2.0])}}
    if design in SAMPLED:
        doc["samples"] = {"lhs": 3, "sobol": 2, "morris": 2}[design]
        doc["axes"] = {k: dict(zip(("min", "max"), GOOD_AXES[k][1])) for k in keys}
    elif design == "zip":
        doc["axes"] = {k: [GOOD_AXES[k][0][i % len(GOOD_AXES[k][0])] for i in range(2)] for k in keys}
    else:
        doc["axes"] = {k: list(GOOD_AXES[k][0]) for k in keys}
    doc["outputs"] = rng.sample(["max_speed_kmh", "cutback_first_s", "max_retarder_outlet_temp_degC",
                                 "full_torque_first_s", "nan_detected"], rng.randint(1, 3))
    return doc


def _random_value(rng: random.Random):
    r = rng.random()
    if r < 0.2:
        return {"min": rng.choice(SCALARS), "max": rng.choice(SCALARS), **({"n": rng.choice([0, 2, 2.5])}
                                                                           if rng.random() < 0.5 else {})}
    if r < 0.35:
        return rng.choice(SCALARS)
    return [rng.choice(SCALARS) for _ in range(rng.randint(0, 3))]


MUTATIONS = [
    lambda d, r: d["axes"].update({r.choice(list(d["axes"])): _random_value(r)}) if isinstance(d.get("axes"), dict)
    else None,
    lambda d, r: d["axes"].update({r.choice(BAD_KEYS): [1, 2]}) if isinstance(d.get("axes"), dict) else None,
    lambda d, r: d.update(design=r.choice(["grid", "zip", "lhs", "sobol", "morris", "factorial", 3, None])),
    lambda d, r: d.update(base=r.choice(["no_such_scenario", 5, "", "r13_type_2a_30kmh", None])),
    lambda d, r: d.update(outputs=r.choice([[], ["max_speed"], [3], ["max_speed_kmh", "max_speed_kmh"], "x"])),
    lambda d, r: d["overrides"].update(duration_s=r.choice([0.0, -1, "x", 1e9, None, 0.25]))
    if isinstance(d.get("overrides"), dict) else None,
    lambda d, r: d.update({r.choice(["samples", "seed", "levels", "second_order", "fill_missing"]):
                           r.choice([2, 4, 3, 0, -1, "4", 2.5, True, {"cutback_first_s": 9.0}, {"nope": 1}])}),
    lambda d, r: d.update(steepest_grade=r.choice([{"hold_s": 20.0, "settle_s": 5.0, "iterations": 2},
                                                   {"hold_s": 1.0}, "fast"])),
    lambda d, r: d.update({r.choice(["axis", "sample", "name", "description", 7]): r.choice(SCALARS)}),
    lambda d, r: d.pop(r.choice(list(d)), None),
    lambda d, r: d.update(overrides=r.choice([{"vehicle.mass_kg": 1e6}, {"road.grade_scale": 20}, [1],
                                              {"commands[0].lever_pct": 50}])),
]


def generate(rng: random.Random) -> dict:
    """A valid sweep, then none (a third of them), one or two random changes of keys, values, types."""
    doc = valid(rng)
    for _ in range(rng.choice([0, 0, 1, 1, 2])):
        rng.choice(MUTATIONS)(doc, rng)
    return doc


def to_text(rng: random.Random, doc: dict) -> str:
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=rng.random() < 0.3)
    r = rng.random()
    lines = text.splitlines()
    if r < 0.05:
        lines.insert(rng.randrange(len(lines) + 1), "axes: [unclosed")
    elif r < 0.1:
        lines.insert(rng.randrange(len(lines) + 1), "\tbase: tab")
    elif r < 0.13:
        lines.append(lines[0])  # a key given twice
    elif r < 0.15:
        return "just text, not a mapping\n"
    return "\n".join(lines) + "\n"


def snapshot(folder):
    if not folder.exists():
        return None
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir")
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def existing(tmp_path_factory):
    """Folders a user may give as --out: a finished sweep, another run's outputs, an empty folder."""
    root = tmp_path_factory.mktemp("existing")
    spec = root / "done.yaml"
    spec.write_text("base: mountain_sine\noverrides: {duration_s: 1.0}\naxes: {vehicle.mass_kg: [30000, 40000]}\n"
                    "outputs: [max_speed_kmh]\n")
    assert main(["sweep", str(spec), "--out", str(root / "sweep"), "--workers", "0", "--quiet"]) == 0
    (root / "run").mkdir()
    (root / "run" / "summary.json").write_text('{"scenario": "mountain_sine"}\n')
    (root / "run" / "results.csv").write_text("mine\n")
    (root / "empty").mkdir()
    return root


def test_generated_specs_work_or_fail_in_one_line_and_change_nothing(tmp_path, existing, capsys):
    rng = random.Random(SEED)
    outcomes = {"ok": 0, "exit_2": 0}
    for i in range(N_SPECS):
        doc = generate(rng)
        path = tmp_path / f"gen{i}.yaml"
        path.write_text(to_text(rng, doc))
        kind = rng.choice(["new", "new", "sweep", "run", "empty"])
        if kind == "new":
            out = tmp_path / f"out{i}"
        else:
            out = tmp_path / f"out{i}"
            out.mkdir()
            for p in (existing / kind).rglob("*"):  # a copy: a run that works may change its own copy
                dest = out / p.relative_to(existing / kind)
                dest.mkdir(parents=True, exist_ok=True) if p.is_dir() else dest.write_bytes(p.read_bytes())
        flags = ["--workers", "0", "--quiet"]
        if rng.random() < 0.2:
            flags.append("--resume")
        if rng.random() < 0.1:
            flags += ["--chunk", str(rng.choice([0, 1, 3]))]
        before = snapshot(out)
        code = main(["sweep", str(path), "--out", str(out), *flags])  # a traceback would fail the test here
        err = capsys.readouterr().err
        assert "Traceback" not in err, (path.read_text(), err)
        if code == 2:
            outcomes["exit_2"] += 1
            assert err.startswith("intarder: error: ") and err.count("\n") == 1, (path.read_text(), err)
            assert snapshot(out) == before, (path.read_text(), err)
        else:
            outcomes["ok"] += 1
            assert code in (0, 1) and (out / "summary.json").is_file(), (code, path.read_text(), err)
    assert outcomes["ok"] >= 8 and outcomes["exit_2"] >= 8, outcomes  # the generator exercises both


def test_the_generator_is_seeded_and_bounded():
    """Same seed, same files (compared as text: nan != nan); a spec that is valid has at most 12 short cases."""
    from intarder_ros.sweep.cases import build_cases
    from intarder_ros.sweep.errors import SweepError

    first, again = random.Random(SEED), random.Random(SEED)
    assert [repr(generate(first)) for _ in range(5)] == [repr(generate(again)) for _ in range(5)]
    rng = random.Random(SEED)
    valid_specs = 0
    for _ in range(2 * N_SPECS):
        try:
            sp = spec_mod.parse(generate(rng))
        except (SweepError, ValueError):
            continue
        valid_specs += 1
        cases = build_cases(sp)
        assert len(cases) <= 12 and all(c.scenario.duration_s <= 400.0 for c in cases)
    assert valid_specs >= N_SPECS // 3
