"""Engine brake (exhaust + compression release), its conditions and heat split;
its torque on the vehicle; the gearbox's brake gear; lever blending."""
import math

import numpy as np
import pytest
from helpers.model_inputs import inputs

from intarder_ros.models import blending as bl
from intarder_ros.models import driver as d
from intarder_ros.models import engine_brake as eb
from intarder_ros.models import parameter_set
from intarder_ros.models import vehicle as v
from intarder_ros.models.params import replace, vector

RPM = 60.0 / (2.0 * math.pi)


@pytest.fixture(scope="module")
def ps():
    return parameter_set.load()


def settle(p, request, rpm, gear=6.0, clutch=1.0, seconds=8.0, dt=1e-3):
    x, y = eb.make_state(), np.zeros(eb.N_Y)
    for _ in range(int(seconds / dt)):
        eb.step(x, p, request, rpm / RPM, gear, clutch, dt, y)
    return x, y


def test_torque_follows_the_curve_and_the_request(ps):
    p = vector(ps.engine_brake)
    tab = ps.engine_brake
    for i, rpm in enumerate(tab.speed_table_rpm):
        if rpm < tab.min_engine_rpm + tab.cut_in_hysteresis_rpm:
            continue  # the fade near the cut-off: test_cut_off_has_hysteresis_and_fades
        _, y = settle(p, 1.0, rpm)
        assert y[eb.Y_TORQUE] == pytest.approx(tab.exhaust_torque_Nm[i] + tab.compression_torque_Nm[i], rel=1e-6)
    # between table points: linear; half the request gives half the torque
    rpm = 0.5 * (tab.speed_table_rpm[3] + tab.speed_table_rpm[4])
    full = 0.5 * (tab.exhaust_torque_Nm[3] + tab.compression_torque_Nm[3]
                  + tab.exhaust_torque_Nm[4] + tab.compression_torque_Nm[4])
    _, y1 = settle(p, 1.0, rpm)
    _, y_half = settle(p, 0.5, rpm)
    assert y1[eb.Y_TORQUE] == pytest.approx(full, rel=1e-6)
    assert y_half[eb.Y_TORQUE] == pytest.approx(0.5 * full, rel=1e-6)
    assert y1[eb.Y_POWER] == pytest.approx(full * rpm / RPM, rel=1e-9)


def test_maximum_power_is_the_mx13_360_kw_at_the_maximum_braking_speed(ps):
    """Engine brake + motoring friction (fuel cut) = the MX-13's 360 kW (doc/parameters.md §2)."""
    pb, pv = vector(ps.engine_brake), vector(ps.vehicle)
    rpms = np.linspace(900.0, 2600.0, 171)
    power = [(eb.full_torque(pb, n) - v.engine_table(pv, v.P_ENG_MOTOR, n)) * n / RPM for n in rpms]
    assert max(power) == pytest.approx(360e3, rel=0.01)
    assert rpms[int(np.argmax(power))] == pytest.approx(ps.engine_brake.max_braking_rpm, abs=310.0)


@pytest.mark.parametrize("gear, clutch, rpm", [(0.0, 1.0, 1800.0), (6.0, 0.0, 1800.0), (6.0, 1.0, 700.0)])
def test_no_torque_in_neutral_with_the_clutch_open_or_near_idle(ps, gear, clutch, rpm):
    _, y = settle(vector(ps.engine_brake), 1.0, rpm, gear=gear, clutch=clutch)
    assert y[eb.Y_TORQUE] == 0.0 and y[eb.Y_ACTIVE] == 0.0 and y[eb.Y_POWER] == 0.0


def hold(x, p, request, rpm, seconds, dt=1e-3):
    """Step an engine brake state at a fixed engine speed; the outputs and the active flag's history."""
    y = np.zeros(eb.N_Y)
    active = []
    for _ in range(int(round(seconds / dt))):
        eb.step(x, p, request, rpm / RPM, 6.0, 1.0, dt, y)
        active.append(y[eb.Y_ACTIVE])
    return y, np.array(active)


def test_cut_off_has_hysteresis_and_fades(ps):
    """Off below the cut-off, on again only above the cut-in; between them the torque fades
    linearly to 0 at the cut-off, so an engine slowing into the cut-off meets no torque step."""
    p = vector(ps.engine_brake)
    off = ps.engine_brake.min_engine_rpm
    on = off + ps.engine_brake.cut_in_hysteresis_rpm
    mid = 0.5 * (off + on)
    x = eb.make_state()
    y, _ = hold(x, p, 1.0, on + 300.0, 3.0)
    assert y[eb.Y_ACTIVE] == 1.0 and y[eb.Y_TORQUE] == pytest.approx(eb.full_torque(p, on + 300.0), rel=1e-3)
    y, act = hold(x, p, 1.0, mid, 3.0)  # slowed into the band: still on, half the torque
    assert act.min() == 1.0 and y[eb.Y_TORQUE] == pytest.approx(0.5 * eb.full_torque(p, mid), rel=1e-3)
    y, _ = hold(x, p, 1.0, off - 1.0, 0.01)  # below the cut-off: off, no torque
    assert y[eb.Y_ACTIVE] == 0.0 and y[eb.Y_TORQUE] == 0.0
    y, act = hold(x, p, 1.0, mid, 3.0)  # back into the band from below: stays off (released)
    assert act.max() == 0.0 and y[eb.Y_TORQUE] < 1e-6 * eb.full_torque(p, mid)
    y, _ = hold(x, p, 1.0, on + 1.0, 0.5 * ps.engine_brake.valve_delay_s)  # above the cut-in: the valves' dead time
    assert y[eb.Y_ACTIVE] == 1.0 and y[eb.Y_TORQUE] < 1e-6 * eb.full_torque(p, on + 1.0)
    y, _ = hold(x, p, 1.0, on + 1.0, 3.0)
    assert y[eb.Y_TORQUE] == pytest.approx(eb.full_torque(p, on + 1.0), rel=1e-3)


def test_an_engine_speed_hovering_at_the_cut_off_does_not_chatter(ps):
    p = vector(ps.engine_brake)
    off = ps.engine_brake.min_engine_rpm
    x, y = eb.make_state(), np.zeros(eb.N_Y)
    flags = []
    for k in range(10_000):  # 10 s, +/- 20 rpm at 5 Hz around the cut-off
        eb.step(x, p, 1.0, (off + 20.0 * math.sin(2.0 * math.pi * 5.0 * k * 1e-3)) / RPM, 6.0, 1.0, 1e-3, y)
        flags.append(y[eb.Y_ACTIVE])
    assert np.count_nonzero(np.diff(flags)) == 1  # off once, never on again


def test_valve_delay_applies_when_the_speed_window_closes(ps):
    """Switching off at the cut-off waits for the valves as switching on does (here without the fade)."""
    p = vector(replace(ps.engine_brake, cut_in_hysteresis_rpm=0.0, valve_delay_s=0.2))
    x = eb.make_state()
    hold(x, p, 1.0, 1500.0, 3.0)
    low = ps.engine_brake.min_engine_rpm - 50.0
    y, act = hold(x, p, 1.0, low, 0.19)
    assert act.max() == 0.0 and y[eb.Y_TORQUE] == pytest.approx(eb.full_torque(p, low), rel=1e-3)
    y, _ = hold(x, p, 1.0, low, 0.5)
    assert y[eb.Y_TORQUE] < 0.01 * eb.full_torque(p, low)


def test_valve_delay_then_first_order_build_up_and_release(ps):
    p = vector(replace(ps.engine_brake, valve_delay_s=0.2, build_up_tau_s=0.3, release_tau_s=0.1))
    x, y = eb.make_state(), np.zeros(eb.N_Y)
    dt, rpm = 1e-3, 1800.0
    full = eb.full_torque(p, rpm)
    t_hist = []
    for _k in range(2000):
        eb.step(x, p, 1.0, rpm / RPM, 6.0, 1.0, dt, y)
        t_hist.append(y[eb.Y_TORQUE])
    t_hist = np.array(t_hist)
    assert np.all(t_hist[:195] == 0.0)  # nothing before the dead time
    # one time constant after the dead time: 63 % of full
    assert t_hist[199 + 300] / full == pytest.approx(1.0 - math.exp(-1.0), abs=0.01)
    # release: the dead time, then the faster lag
    for _k in range(199):
        eb.step(x, p, 0.0, rpm / RPM, 6.0, 1.0, dt, y)
    assert y[eb.Y_TORQUE] > 0.9 * full
    for _k in range(101):
        eb.step(x, p, 0.0, rpm / RPM, 6.0, 1.0, dt, y)
    assert y[eb.Y_TORQUE] / full < math.exp(-1.0) + 0.02


def test_heat_goes_to_exhaust_and_a_share_to_the_coolant(ps):
    p = vector(replace(ps.engine_brake, coolant_heat_share=0.25))
    x, y = settle(p, 1.0, 2000.0)
    assert y[eb.Y_HEAT_COOL] == pytest.approx(0.25 * y[eb.Y_POWER], rel=1e-12)
    assert y[eb.Y_HEAT_EXH] == pytest.approx(0.75 * y[eb.Y_POWER], rel=1e-12)
    assert x[eb.X_E_EXH] + x[eb.X_E_COOL] == pytest.approx(x[eb.X_E], rel=1e-12)


def test_vehicle_takes_the_engine_brake_through_the_driveline_only_in_gear(ps):
    p = vector(ps.vehicle)
    x0 = v.make_state(p, 20.0)
    ig = v.gear_ratio(p, x0[v.X_GEAR])
    eta = ps.vehicle.gearbox_efficiency * ps.vehicle.axle_efficiency
    x, y, y0 = x0.copy(), np.zeros(v.N_Y), np.zeros(v.N_Y)
    v.step(x0.copy(), p, inputs(v, gear_req=x0[v.X_GEAR]), 1e-3, y0)
    v.step(x, p, inputs(v, gear_req=x0[v.X_GEAR], t_eb_nm=1000.0), 1e-3, y)
    f = 1000.0 * ig * ps.vehicle.axle_ratio / ps.vehicle.wheel_radius_m / eta
    assert y[v.Y_F_EB] == pytest.approx(f * math.tanh(20.0 / 0.05), rel=1e-9)
    assert y[v.Y_ACC] < y0[v.Y_ACC]
    # shifting (clutch open): the engine brake does not reach the wheels
    xs = x0.copy()
    xs[v.X_SHIFT] = 1.0
    v.step(xs, p, inputs(v, gear_req=xs[v.X_GEAR], t_eb_nm=1000.0), 1e-3, y)
    assert y[v.Y_F_EB] == 0.0 and y[v.Y_CLUTCH] == 0.0


def vehicle_outputs(kmh, gear, acc=0.0, t_ds=0.0, f_eb=0.0):
    y = np.zeros(v.N_Y)
    y[v.Y_V], y[v.Y_GEAR], y[v.Y_ACC], y[v.Y_T_DS], y[v.Y_F_EB] = kmh / 3.6, gear, acc, t_ds, f_eb
    return y


def test_speed_after_a_shift_adds_what_the_open_clutch_takes_away(ps):
    pv, vp = vector(ps.vehicle), ps.vehicle
    m_gap = vp.mass_kg + vp.wheel_inertia_kg_m2 / vp.wheel_radius_m ** 2
    # held at 30 km/h by the engine brake: in the shift its 20 kN are gone
    y = vehicle_outputs(30.0, 6, acc=0.0, f_eb=20000.0)
    assert d.speed_after_shift(pv, y) == pytest.approx(30.0 / 3.6 + 20000.0 / m_gap * vp.shift_time_s, rel=1e-9)
    # driving (positive drive torque) at a steady speed: the shift loses the drive, the truck slows
    y = vehicle_outputs(30.0, 6, acc=0.0, t_ds=1000.0)
    assert d.speed_after_shift(pv, y) < 30.0 / 3.6


def test_brake_gear_is_one_band_no_shift_ends_above_the_maximum_and_none_is_undone(ps):
    """The brake-gear rule (driver.py): hold inside the band, down to end at or below the maximum
    braking speed less the hysteresis, up to end at or below it; at the speed a shift ends the
    new gear is held (no hunting); never below the lowest braking gear unless below idle."""
    pv, pd, dp, vp = vector(ps.vehicle), vector(ps.driver), ps.driver, ps.vehicle
    up = vp.engine_max_rpm - dp.overspeed_margin_rpm
    checked = {"down": 0, "up": 0, "hold": 0}
    for kmh in np.arange(6.0, 100.0, 1.5):
        for acc in (-0.5, 0.0, 0.5, 1.0):
            v_now, v_end = kmh / 3.6, max(kmh / 3.6 + acc * vp.shift_time_s, 0.0)
            for gear in range(1, v.N_GEARS + 1):
                rpm_now = d.rpm_in_gear(pv, v_now, gear)
                if rpm_now > vp.engine_max_rpm:
                    continue
                g = d.brake_gear_for(pd, pv, v_now, v_end, gear)
                rpm_end = d.rpm_in_gear(pv, v_end, g)
                if g < gear and rpm_now >= vp.engine_idle_rpm:
                    checked["down"] += 1
                    assert rpm_now < dp.brake_gear_low_rpm and g >= dp.lowest_brake_gear
                    assert rpm_end <= dp.engine_brake_gear_rpm - dp.brake_gear_hysteresis_rpm
                elif g > gear:
                    checked["up"] += 1
                    assert rpm_now > up and (rpm_end <= dp.engine_brake_gear_rpm or g == v.N_GEARS)
                elif g == gear:  # inside the band, or above it but back inside by the end of a shift
                    checked["hold"] += 1
                    assert rpm_now <= up or d.rpm_in_gear(pv, v_end, gear) <= up or gear == v.N_GEARS
                if g != gear and rpm_end >= vp.engine_idle_rpm:
                    assert d.brake_gear_for(pd, pv, v_end, v_end, g) == g, (kmh, acc, gear, g)
    assert min(checked.values()) > 20, checked


def test_driver_requests_the_brake_gear_only_while_asked_to(ps):
    pv, pd = vector(ps.vehicle), vector(ps.driver)
    y = np.zeros(d.N_Y)
    yv = vehicle_outputs(40.0, 12)
    x = d.make_state(12)
    d.step(x, pd, pv, yv, inputs(d, target_mps=40.0 / 3.6, retarder_applied=1.0, brake_gear=1.0), 1e-3, y)
    assert y[d.Y_GEAR_REQ] == d.brake_gear_for(pd, pv, 40.0 / 3.6, d.speed_after_shift(pv, yv), 12) < 11
    x = d.make_state(12)
    d.step(x, pd, pv, yv, inputs(d, target_mps=40.0 / 3.6, retarder_applied=1.0), 1e-3, y)
    assert y[d.Y_GEAR_REQ] == 11  # the ordinary rule: one down below the downshift speed


def test_driver_shifts_up_and_brakes_above_the_engine_speed_limit(ps):
    pv, pd = vector(ps.vehicle), vector(ps.driver)
    kmh = 60.0  # in 6th gear: far above 2,500 rpm
    yv = vehicle_outputs(kmh, 6)
    for brake_gear in (0.0, 1.0):
        x = d.make_state(6)
        y = np.zeros(d.N_Y)
        d.step(x, pd, pv, yv, inputs(d, target_mps=kmh / 3.6, retarder_applied=1.0, brake_enabled=1.0,
                                     brake_gear=brake_gear), 1e-3, y)
        w_ds = kmh / 3.6 / ps.vehicle.wheel_radius_m * ps.vehicle.axle_ratio
        assert y[d.Y_GEAR_REQ] > 6
        assert w_ds * ps.vehicle.gear_ratios[int(y[d.Y_GEAR_REQ]) - 1] * RPM <= ps.vehicle.engine_max_rpm
        assert y[d.Y_BRAKE] > 0.0  # service brake allowed: it brakes on the excess
    x = d.make_state(6)
    d.step(x, pd, pv, yv, inputs(d, target_mps=kmh / 3.6, retarder_applied=1.0), 1e-3, y)
    assert y[d.Y_BRAKE] == 0.0  # not allowed: it does not


@pytest.mark.parametrize("lever, mapping, ret, req", [
    (0.0, bl.MAPPING_DAF, 0.0, 0.0), (33.0, bl.MAPPING_DAF, 40.0, 0.0), (66.0, bl.MAPPING_DAF, 80.0, 0.0),
    (100.0, bl.MAPPING_DAF, 100.0, 1.0), (33.0, bl.MAPPING_THESIS, 33.0, 0.0),
    (66.0, bl.MAPPING_THESIS, 66.0, 0.0), (100.0, bl.MAPPING_THESIS, 100.0, 0.0),
])
def test_lever_stages(ps, lever, mapping, ret, req):
    x, y = bl.make_state(), np.zeros(bl.N_Y)
    bl.step(x, vector(ps.blending), inputs(bl, lever_pct=lever, mapping=mapping), 1e-3, y)
    assert y[bl.Y_RET_PCT] == ret and y[bl.Y_EB_REQ] == req


def test_bremsomatic_stage_ramps_only_when_the_retarder_is_saturated(ps):
    """... and the speed is still rising; the brake gear is pre-selected only then, and held."""
    p, bp = vector(ps.blending), ps.blending
    ramp = bp.bremso_eb_ramp_per_s
    x, y = bl.make_state(), np.zeros(bl.N_Y)
    fast = 20.0 + 2.0 * bp.bremso_eb_on_mps

    def run(n, v0, dv, m_cmd, set_mps=20.0, armed=1.0):
        gear = []
        for k in range(n):
            u = inputs(bl, bremso_eb_on=armed, set_mps=set_mps, v_mps=v0 + dv * k, m_cmd_nm=m_cmd, m_lim_nm=4000.0)
            bl.step(x, p, u, 1e-3, y)
            gear.append(y[bl.Y_BRAKE_GEAR])
        return np.array(gear)

    gear = run(1000, fast, 1e-6, 2000.0)  # over the set speed and rising, retarder below its limit: nothing
    assert y[bl.Y_EB_REQ] == 0.0 and gear.max() == 0.0
    gear = run(1000, fast, -1e-6, 4000.0)  # at its limit, but the speed falls: the retarder holds it
    assert y[bl.Y_EB_REQ] == 0.0 and gear.max() == 0.0
    gear = run(1000, fast, 1e-6, 4000.0)  # at its limit and rising: ramps, the brake gear comes with it
    assert y[bl.Y_EB_REQ] == pytest.approx(min(ramp * 1.0, 1.0), rel=1e-6) and gear.min() == 1.0
    run(100, 19.0, 0.0, 0.0)  # below the set speed: ramps down
    assert y[bl.Y_EB_REQ] == pytest.approx(max(min(ramp, 1.0) - 0.1 * ramp, 0.0), rel=1e-6)
    run(10, fast, 1e-6, 4000.0, armed=0.0)  # the stage switched off: no request, no brake gear
    assert y[bl.Y_EB_REQ] == 0.0 and y[bl.Y_BRAKE_GEAR] == 0.0


def test_the_brake_gear_is_pre_selected_just_before_the_stage_and_held(ps):
    p, bp = vector(ps.blending), ps.blending
    x, y = bl.make_state(), np.zeros(bl.N_Y)
    v = 20.0 + 0.5 * bp.bremso_eb_on_mps  # above the set speed, not yet by the stage's margin
    for k in range(100):
        bl.step(x, p, inputs(bl, bremso_eb_on=1.0, set_mps=20.0, v_mps=v + 1e-6 * k, m_cmd_nm=4000.0,
                             m_lim_nm=4000.0), 1e-3, y)
    assert y[bl.Y_BRAKE_GEAR] == 1.0 and y[bl.Y_EB_REQ] == 0.0  # pre-selected, the stage not used
    n_hold = int(round(bp.bremso_eb_preselect_hold_s / 1e-3))
    held = []
    for _ in range(n_hold + 10):  # the retarder no longer at its limit: held, then released
        bl.step(x, p, inputs(bl, bremso_eb_on=1.0, set_mps=20.0, v_mps=v, m_cmd_nm=2000.0, m_lim_nm=4000.0), 1e-3, y)
        held.append(y[bl.Y_BRAKE_GEAR])
    assert min(held[:n_hold - 5]) == 1.0 and held[-1] == 0.0
