"""Vehicle, driver and EST42 ECU models."""
import math

import numpy as np
import pytest
from helpers.model_inputs import inputs

from intarder_ros.models import driver as d
from intarder_ros.models import ecu as e
from intarder_ros.models import parameter_set
from intarder_ros.models import vehicle as v
from intarder_ros.models.params import replace, vector

G = 9.80665


@pytest.fixture(scope="module")
def ps():
    return parameter_set.load()


def test_coasting_force_terms(ps):
    """Clutch open (shifting), no retarder: deceleration = grade + rolling + aero over m_eff."""
    p = vector(replace(ps.vehicle, shift_time_s=5.0))
    x = v.make_state(p, 20.0)
    y = np.zeros(v.N_Y)
    x[v.X_SHIFT] = 1.0  # clutch open
    grade = math.atan(0.02)
    v.step(x, p, inputs(v, gear_req=x[v.X_GEAR], grade_rad=grade), 1e-3, y)
    m = ps.vehicle.mass_kg
    m_eff = m + ps.vehicle.wheel_inertia_kg_m2 / ps.vehicle.wheel_radius_m ** 2
    f = m * G * math.sin(grade) + m * G * math.cos(grade) * ps.vehicle.rolling_coeff * math.tanh(20 / 0.05) \
        + 0.5 * ps.vehicle.air_density_kg_m3 * ps.vehicle.drag_area_m2 * 400.0
    assert y[v.Y_ACC] == pytest.approx(-f / m_eff, rel=1e-9)


def test_retarder_torque_decelerates_through_axle(ps):
    p = vector(ps.vehicle)
    x = v.make_state(p, 20.0)
    y0, y1 = np.zeros(v.N_Y), np.zeros(v.N_Y)
    x1 = x.copy()
    v.step(x, p, inputs(v, gear_req=x[v.X_GEAR]), 1e-3, y0)
    v.step(x1, p, inputs(v, gear_req=x1[v.X_GEAR], m_ret_ds_nm=3000.0), 1e-3, y1)
    assert y1[v.Y_F_RET] == pytest.approx(3000.0 * ps.vehicle.axle_ratio / ps.vehicle.wheel_radius_m, rel=1e-6)
    assert y1[v.Y_ACC] < y0[v.Y_ACC]


def test_no_rolling_back(ps):
    p = vector(ps.vehicle)
    x = v.make_state(p, 0.01)
    y = np.zeros(v.N_Y)
    for _ in range(2000):
        v.step(x, p, inputs(v, brake=1.0, gear_req=x[v.X_GEAR], grade_rad=math.atan(0.1), m_ret_ds_nm=4000.0), 1e-3, y)
    assert y[v.Y_V] == 0.0


def test_driver_holds_speed_on_flat_and_shifts(ps):
    pv, pd = vector(ps.vehicle), vector(ps.driver)
    x = v.make_state(pv, 5.0)
    xd = d.make_state(int(x[v.X_GEAR]))
    y, yd = np.zeros(v.N_Y), np.zeros(d.N_Y)
    y[v.Y_V] = 5.0
    y[v.Y_GEAR] = x[v.X_GEAR]
    gears = set()
    ud, uv = inputs(d, target_mps=60 / 3.6), inputs(v)
    for _ in range(200_000):  # 200 s
        d.step(xd, pd, pv, y, ud, 1e-3, yd)
        uv[v.U_ACCEL], uv[v.U_BRAKE], uv[v.U_GEAR_REQ] = yd[d.Y_ACCEL], yd[d.Y_BRAKE], yd[d.Y_GEAR_REQ]
        v.step(x, pv, uv, 1e-3, y)
        gears.add(int(y[v.Y_GEAR]))
    assert y[v.Y_V] * 3.6 == pytest.approx(60.0, abs=1.0)
    assert len(gears - {0}) >= 3  # it shifted up through several gears


def test_driver_service_brake_only_when_enabled(ps):
    pv, pd = vector(ps.vehicle), vector(ps.driver)
    xd = d.make_state(10)
    yd, yv = np.zeros(d.N_Y), np.zeros(v.N_Y)
    yv[v.Y_V], yv[v.Y_GEAR] = 25.0, 10
    d.step(xd, pd, pv, yv, inputs(d, target_mps=15.0), 1e-3, yd)
    assert yd[d.Y_BRAKE] == 0.0
    d.step(xd, pd, pv, yv, inputs(d, target_mps=15.0, brake_enabled=1.0), 1e-3, yd)
    assert yd[d.Y_BRAKE] > 0.0 and yd[d.Y_ACCEL] == 0.0


def _ecu(ps, n, **kw):
    p = vector(ps.ecu)
    x = e.make_state()
    y = np.zeros(e.N_Y)
    args = dict(v_mps=20.0, w_ds=100.0, ntc=10000.0, lever=0.0, demand=0.0, set_mps=0.0, linear=0.0)
    args.update(kw)
    u = inputs(e, v_mps=args["v_mps"], w_ds_rad_s=args["w_ds"], ntc_ohm=args["ntc"], lever_pct=args["lever"],
               demand_pct=args["demand"], set_mps=args["set_mps"], linear=args["linear"])
    for _ in range(n):
        e.step(x, p, u, 1e-3, y)
    return y


def _ntc(t):
    from intarder_ros.models.cooling import ntc_resistance
    return ntc_resistance(10000.0, 3950.0, t)


def test_lever_stages_feed_forward_and_power_limit(ps):
    ips = [_ecu(ps, 50, lever=lev, ntc=_ntc(80.0), w_ds=60.0)[e.Y_IP] for lev in (0, 33, 66, 100)]
    assert ips[0] == 0.0 and ips[1] < ips[2] < ips[3]
    y = _ecu(ps, 50, lever=100.0, ntc=_ntc(80.0), w_ds=200.0)
    assert y[e.Y_M_LIM] == pytest.approx(ps.ecu.max_power_W / 200.0, rel=1e-6)
    assert y[e.Y_M_CMD] == pytest.approx(y[e.Y_M_LIM])


def test_temperature_cutback(ps):
    mid = 0.5 * (ps.ecu.cutback_start_degC + ps.ecu.cutback_end_degC)
    cool = _ecu(ps, 50, lever=100.0, ntc=_ntc(80.0), w_ds=60.0)
    warm = _ecu(ps, 50, lever=100.0, ntc=_ntc(mid), w_ds=60.0)
    hot = _ecu(ps, 50, lever=100.0, ntc=_ntc(ps.ecu.cutback_end_degC + 2), w_ds=60.0)
    assert cool[e.Y_DERATE] == 1.0
    assert warm[e.Y_DERATE] == pytest.approx(0.5, abs=0.01)
    assert warm[e.Y_T_MEAS] == pytest.approx(mid, abs=0.01)
    assert hot[e.Y_IP] == 0.0 and cool[e.Y_IP] > warm[e.Y_IP] > 0.0


def test_nonlinear_controller_ramps_at_constant_slope(ps):
    """EST42 (Fig. 6.10): Ip integrates the sign of the error, slope independent of its size."""
    small = _ecu(ps, 2000, v_mps=20.1, set_mps=20.0, ntc=_ntc(80.0))[e.Y_IP]
    large = _ecu(ps, 2000, v_mps=22.0, set_mps=20.0, ntc=_ntc(80.0))[e.Y_IP]
    ramp = ps.ecu.bremso_ramp_A_per_s * 2.0
    kp = ps.ecu.bremso_kp_nl_A_s_per_m
    assert small == pytest.approx(ramp + kp * 0.1, rel=0.02)
    assert large == pytest.approx(ramp + kp * 2.0, rel=0.02)
    lin_small = _ecu(ps, 2000, v_mps=20.1, set_mps=20.0, linear=1.0, ntc=_ntc(80.0))[e.Y_IP]
    lin_large = _ecu(ps, 2000, v_mps=22.0, set_mps=20.0, linear=1.0, ntc=_ntc(80.0))[e.Y_IP]
    assert lin_large / lin_small == pytest.approx(20.0, rel=0.02)  # linear in the error


def test_ecu_cycle_holds_outputs(ps):
    p = vector(ps.ecu)
    x = e.make_state()
    y = np.zeros(e.N_Y)
    seen = []
    for k in range(30):
        e.step(x, p, inputs(e, v_mps=20.0, w_ds_rad_s=100.0, ntc_ohm=_ntc(80.0), demand_pct=float(k)), 1e-3, y)
        seen.append(y[e.Y_IP])
    changes = np.flatnonzero(np.diff(seen))
    assert np.all(np.diff(changes) == round(ps.ecu.cycle_s / 1e-3))


def test_dyno_hold_and_initial_speed_agree(ps):
    """On the dyno the held shaft speed sets the outputs, and the initial speed matches them."""
    from types import SimpleNamespace

    from intarder_ros.units import RPM_PER_RAD_S

    p = vector(ps.vehicle)
    y = np.zeros(v.N_Y)
    w = 1500.0 / RPM_PER_RAD_S
    v.dyno_hold(y, p, w)
    assert y[v.Y_W_DS] == w and y[v.Y_GEAR] == v.N_GEARS
    assert y[v.Y_W_ENG] == max(w, ps.vehicle.engine_idle_rpm / RPM_PER_RAD_S)
    dyno = SimpleNamespace(dyno_rpm=1500.0, initial_speed_mps=3.0)
    assert v.initial_speed_mps(dyno, p) == pytest.approx(y[v.Y_V], rel=1e-12)
    assert v.initial_speed_mps(SimpleNamespace(dyno_rpm=None, initial_speed_mps=3.0), p) == 3.0
    v.dyno_hold(y, p, 10.0)  # slower than idle: the engine idles, the shaft does not
    assert y[v.Y_W_ENG] == ps.vehicle.engine_idle_rpm / RPM_PER_RAD_S and y[v.Y_W_DS] == 10.0
