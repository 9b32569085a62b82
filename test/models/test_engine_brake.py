"""Engine brake (exhaust + compression release), its conditions and heat split;
its torque on the vehicle; the gearbox's brake gear; lever blending."""
import math

import numpy as np
import pytest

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
        if rpm < tab.min_engine_rpm:
            continue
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
    v.step(x0.copy(), p, 0.0, 0.0, x0[v.X_GEAR], 0.0, 0.0, 1e-3, y0)
    v.step(x, p, 0.0, 0.0, x0[v.X_GEAR], 0.0, 0.0, 1e-3, y, 1000.0)
    f = 1000.0 * ig * ps.vehicle.axle_ratio / ps.vehicle.wheel_radius_m / eta
    assert y[v.Y_F_EB] == pytest.approx(f * math.tanh(20.0 / 0.05), rel=1e-9)
    assert y[v.Y_ACC] < y0[v.Y_ACC]
    # shifting (clutch open): the engine brake does not reach the wheels
    xs = x0.copy()
    xs[v.X_SHIFT] = 1.0
    v.step(xs, p, 0.0, 0.0, xs[v.X_GEAR], 0.0, 0.0, 1e-3, y, 1000.0)
    assert y[v.Y_F_EB] == 0.0 and y[v.Y_CLUTCH] == 0.0


def test_brake_gear_is_the_lowest_gear_below_the_maximum_braking_speed(ps):
    pv, pd = vector(ps.vehicle), vector(ps.driver)
    limit = ps.driver.engine_brake_gear_rpm
    for kmh in (25.0, 40.0, 60.0, 85.0):
        w_ds = kmh / 3.6 / ps.vehicle.wheel_radius_m * ps.vehicle.axle_ratio
        g = d.brake_gear_for(pd, pv, w_ds, limit, v.N_GEARS)
        rpm = [w_ds * r * RPM for r in ps.vehicle.gear_ratios]
        assert rpm[g - 1] <= limit
        assert g == 1 or rpm[g - 2] > limit - ps.driver.brake_gear_hysteresis_rpm
    # the driver requests that gear while the engine brake is on, and not without it
    x = d.make_state(12)
    y = np.zeros(d.N_Y)
    d.step(x, pd, pv, 40.0 / 3.6, 12.0, 40.0 / 3.6, 1.0, 0.0, 1e-3, y, 1.0)
    w_ds = 40.0 / 3.6 / ps.vehicle.wheel_radius_m * ps.vehicle.axle_ratio
    assert y[d.Y_GEAR_REQ] == d.brake_gear_for(pd, pv, w_ds, limit, 12) < 12
    x = d.make_state(12)
    d.step(x, pd, pv, 40.0 / 3.6, 12.0, 40.0 / 3.6, 1.0, 0.0, 1e-3, y, 0.0)
    assert y[d.Y_GEAR_REQ] == 11  # the ordinary rule: one down below the downshift speed


def test_driver_shifts_up_and_brakes_above_the_engine_speed_limit(ps):
    pv, pd = vector(ps.vehicle), vector(ps.driver)
    kmh = 60.0  # in 6th gear: far above 2,500 rpm
    x = d.make_state(6)
    y = np.zeros(d.N_Y)
    d.step(x, pd, pv, kmh / 3.6, 6.0, kmh / 3.6, 1.0, 1.0, 1e-3, y)
    w_ds = kmh / 3.6 / ps.vehicle.wheel_radius_m * ps.vehicle.axle_ratio
    assert y[d.Y_GEAR_REQ] > 6
    assert w_ds * ps.vehicle.gear_ratios[int(y[d.Y_GEAR_REQ]) - 1] * RPM <= ps.vehicle.engine_max_rpm
    assert y[d.Y_BRAKE] > 0.0  # service brake allowed: it brakes on the excess
    x = d.make_state(6)
    d.step(x, pd, pv, kmh / 3.6, 6.0, kmh / 3.6, 1.0, 0.0, 1e-3, y)
    assert y[d.Y_BRAKE] == 0.0  # not allowed: it does not


@pytest.mark.parametrize("lever, mapping, ret, req", [
    (0.0, bl.MAPPING_DAF, 0.0, 0.0), (33.0, bl.MAPPING_DAF, 40.0, 0.0), (66.0, bl.MAPPING_DAF, 80.0, 0.0),
    (100.0, bl.MAPPING_DAF, 100.0, 1.0), (33.0, bl.MAPPING_THESIS, 33.0, 0.0),
    (66.0, bl.MAPPING_THESIS, 66.0, 0.0), (100.0, bl.MAPPING_THESIS, 100.0, 0.0),
])
def test_lever_stages(ps, lever, mapping, ret, req):
    x, y = bl.make_state(), np.zeros(bl.N_Y)
    bl.step(x, vector(ps.blending), lever, mapping, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3, y)
    assert y[bl.Y_RET_PCT] == ret and y[bl.Y_EB_REQ] == req


def test_bremsomatic_stage_ramps_only_when_the_retarder_is_saturated(ps):
    p = vector(ps.blending)
    ramp = ps.blending.bremso_eb_ramp_per_s
    x, y = bl.make_state(), np.zeros(bl.N_Y)
    fast = 20.0 + 2.0 * ps.blending.bremso_eb_on_mps
    for _ in range(1000):  # over the set speed, retarder below its limit: nothing
        bl.step(x, p, 0.0, 0.0, 0.0, 1.0, 20.0, fast, 2000.0, 4000.0, 1e-3, y)
    assert y[bl.Y_EB_REQ] == 0.0
    for _ in range(1000):  # at its limit: ramps
        bl.step(x, p, 0.0, 0.0, 0.0, 1.0, 20.0, fast, 4000.0, 4000.0, 1e-3, y)
    assert y[bl.Y_EB_REQ] == pytest.approx(min(ramp * 1.0, 1.0), rel=1e-6)
    for _ in range(100):  # below the set speed: ramps down
        bl.step(x, p, 0.0, 0.0, 0.0, 1.0, 20.0, 19.0, 0.0, 4000.0, 1e-3, y)
    assert y[bl.Y_EB_REQ] == pytest.approx(max(min(ramp, 1.0) - 0.1 * ramp, 0.0), rel=1e-6)
    for _ in range(10):  # the stage switched off: no request
        bl.step(x, p, 0.0, 0.0, 0.0, 0.0, 20.0, fast, 4000.0, 4000.0, 1e-3, y)
    assert y[bl.Y_EB_REQ] == 0.0
