"""Our models as FMI 2.0 co-simulation FMUs (`intarder fmu build`):
- every FMU passes fmpy's validation with no problem; its variables carry units, descriptions and the
  parameter table's start, min and max; GUID and version are in modelDescription.xml;
- the build is reproducible (the same bytes), and the GUID follows the content;
- fmpy's simulate_fmu of each FMU, given the inputs logged from an in-process engine run of
  mountain_sine, gives the engine's outputs (to 1e-9 relative; in fact to the last digit);
- refusals: a parameter out of range at initialisation, a NaN or out-of-range input, a step that is
  not a whole multiple of the model step, a parameter set after initialisation: fmi2Error and a
  logged message naming the variable and the valid range; a whole multiple is n model steps.
"""
from __future__ import annotations

import dataclasses
import math
import zipfile

import numpy as np
import pytest
from helpers.engine_trace import trace

from intarder_ros import __version__
from intarder_ros.fmi.build import build
from intarder_ros.fmi.importer import Fmu, FmuCallError, extracted
from intarder_ros.fmi.plants import PLANTS, SECTION_CLASSES
from intarder_ros.models import parameter_set
from intarder_ros.models.params import replace

TRACE_S = 25.0  # mountain_sine past its first cutback (about 19 s): lever braking, booster, fill, heating, derate


@pytest.fixture(scope="module")
def engine_trace():
    return trace("mountain_sine", TRACE_S)


def test_every_fmu_passes_fmpy_validation_with_units_ranges_guid_and_version(fmus):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    ps = parameter_set.load()
    for model, path in fmus.items():
        assert validate_fmu(str(path)) == [], model
        md = read_model_description(str(path))
        assert md.guid.startswith("{") and md.version.startswith(__version__ + "+") and md.coSimulation is not None
        assert float(md.defaultExperiment.stepSize) == PLANTS[model].STEP_S
        units = {u.name for u in md.unitDefinitions}
        by_name = {v.name: v for v in md.modelVariables}
        assert all(v.unit in units for v in md.modelVariables if v.unit), model
        assert all(v.description for v in md.modelVariables), model
        for v in md.modelVariables:
            if v.causality == "input":
                assert v.start is not None and float(v.min) <= float(v.start) <= float(v.max), v.name
        # a parameter: its node's ROS name, the config value as start, the parameter table's range and unit
        for section, prefix in PLANTS[model].SECTIONS:
            obj = getattr(ps, section)
            for f in dataclasses.fields(SECTION_CLASSES[section]):
                value = getattr(obj, f.name)
                name = f"{prefix}.{f.name}" + ("[0]" if f.metadata["length"] else "")
                v = by_name[name]
                assert (v.causality, v.variability) == ("parameter", "fixed")
                assert float(v.start) == float(value[0] if f.metadata["length"] else value)
                assert (float(v.min), float(v.max)) == (f.metadata["lo"], f.metadata["hi"])
                assert (v.unit or "-") == (f.metadata["unit"] if f.metadata["unit"] != "1" else "-")
    cooling = {v.name: v for v in read_model_description(str(fmus["cooling"])).modelVariables}
    assert cooling["cooling.state.retarder_outlet_degC"].unit == "degC"
    assert cooling["vehicle.state.engine_rad_s"].unit == "rad/s"


def test_the_build_is_reproducible_and_the_guid_follows_the_content(fmus, tmp_path):
    again = build("cooling", tmp_path / "cooling.fmu")
    assert again.read_bytes() == fmus["cooling"].read_bytes()
    ps = parameter_set.load()
    other = dataclasses.replace(ps, cooling=replace(ps.cooling, fan_tau_s=ps.cooling.fan_tau_s * 2.0))
    changed = build("cooling", tmp_path / "changed.fmu", params=other)
    guid = {p: _guid(p) for p in (again, changed)}
    assert guid[again] != guid[changed]


def _guid(path) -> str:
    with zipfile.ZipFile(path) as z:
        text = z.read("modelDescription.xml").decode()
    return text.split('guid="', 1)[1].split('"', 1)[0]


@pytest.mark.parametrize("model", list(PLANTS))
def test_fmpy_simulate_fmu_given_the_engines_inputs_gives_the_engines_outputs(fmus, engine_trace, model):
    from fmpy import simulate_fmu

    table, reference, start = engine_trace[model]
    dt = PLANTS[model].STEP_S
    res = simulate_fmu(str(extracted(fmus[model])), stop_time=len(table) * dt, step_size=dt, output_interval=dt,
                       input=table, start_values=start)
    assert len(res) == len(table) + 1 and len(reference) == len(PLANTS[model].OUTPUTS)
    moved = 0
    for name, ref in reference.items():
        got = res[name]
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * max(float(np.max(np.abs(ref))), 1e-300),
                                   err_msg=f"{model}: {name}")
        moved += bool(np.ptp(ref) > 0)
    assert moved >= len(reference) // 3  # the comparison looks at signals that move, not at constants


def test_a_parameter_out_of_range_is_refused_at_initialisation_naming_it_and_its_range(fmus):
    f = Fmu(fmus["cooling"], "refusals_1")
    try:
        with pytest.raises(FmuCallError) as err:
            f.initialize({"cooling_system.model.substeps": 500.0})
        assert err.value.status == 3  # fmi2Error
        assert "fmi2ExitInitializationMode" in str(err.value)
        assert "cooling_system.model.substeps = 500.0 is out of range: valid 1.0 .. 100.0" in str(err.value)
        with pytest.raises(FmuCallError, match="parameters refused at initialisation"):
            f.step(0.0, 0.1)
    finally:
        f.close()
    f = Fmu(fmus["truck"], "refusals_2")  # a table whose order the model relies on, and a setting
    try:
        with pytest.raises(FmuCallError, match=r"lever_mapping = 0.5 is out of range: valid 0 or 1"):
            f.initialize({"lever_mapping": 0.5})
    finally:
        f.close()


def test_bad_inputs_and_steps_are_refused_with_fmi2error_and_a_message(fmus):
    f = Fmu(fmus["retarder"], "refusals_3")
    try:
        f.initialize({})
        ws, ip = f.refs(["vehicle.joint_states.driveshaft.velocity"]), f.refs(["retarder.command.proportional_valve.effort"])
        torque = f.refs(["retarder.joint_states.driveshaft.effort"])
        f.set_real(ws, [100.0])
        f.set_real(ip, [1.0])
        for bad, why in ((math.nan, "nan is out of range"), (7.0, "7.0 is out of range: valid 0 .. 5 [A]")):
            with pytest.raises(FmuCallError, match="fmi2SetReal returned fmi2Error") as err:
                f.set_real(ip, [bad])
            assert f"retarder.command.proportional_valve.effort = {why}" in str(err.value)
        assert list(f.get_real(ip)) == [1.0]  # the refused value was not taken
        with pytest.raises(FmuCallError, match=r"whole multiple of the model step 0.001 s") as err:
            f.step(0.0, 0.0015)
        assert err.value.status == 3
        with pytest.raises(FmuCallError, match="can be set only before initialisation"):
            f.set_real(f.refs(["retarder_plant.model.step_up_ratio"]), [2.0])
        with pytest.raises(FmuCallError, match="is an output"):
            f.set_real(torque, [1.0])
        f.step(0.0, 0.2)  # 200 model steps in one communication step
        three = list(f.get_real(torque))
    finally:
        f.close()
    g = Fmu(fmus["retarder"], "refusals_4")
    try:
        g.initialize({})
        g.set_real(g.refs(["vehicle.joint_states.driveshaft.velocity"]), [100.0])
        g.set_real(g.refs(["retarder.command.proportional_valve.effort"]), [1.0])
        for k in range(200):
            g.step(k * 0.001, 0.001)
        assert list(g.get_real(g.refs(["retarder.joint_states.driveshaft.effort"]))) == three != [0.0]
    finally:
        g.close()


def test_fmu_list_and_info_show_the_models_and_any_fmus_variables_with_units(fmus, capsys):
    from intarder_ros import cli

    assert cli.main(["fmu", "list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in listed] == list(PLANTS)
    assert cli.main(["fmu", "info", str(fmus["cooling"])]) == 0
    text = capsys.readouterr().out
    assert "FMI 2.0 co-simulation" in text and "GUID {" in text
    row = next(ln for ln in text.splitlines() if ln.startswith("cooling.state.retarder_outlet_degC "))
    assert row.split()[1:5] == ["output", "continuous", "Real", "degC"]
    row = next(ln for ln in text.splitlines() if ln.startswith("cooling_system.model.substeps "))
    assert "parameter" in row and "1.0 .. 100.0" in row
