"""Cooling circuit (thesis ch. 5): steady state, energy balance, thermostat, fan."""
import numpy as np
import pytest
from helpers.model_inputs import inputs

from intarder_ros.models import cooling as c
from intarder_ros.models import parameter_set
from intarder_ros.models.params import replace, vector

DT = 0.1


@pytest.fixture(scope="module")
def params():
    return parameter_set.section("cooling")


def _run(p, x, n, p_ret=0.0, w_eng=130.0, p_eng=60e3, load=0.3, v=16.7, amb=20.0):
    y = np.zeros(c.N_Y)
    u = inputs(c, p_ret_w=p_ret, w_eng_rad_s=w_eng, p_eng_w=p_eng, load=load, v_mps=v, t_amb_degc=amb)
    rows = []
    for _ in range(n):
        c.step(x, p, u, DT, y)
        rows.append(y.copy())
    return np.array(rows)


def test_reaches_steady_state_without_retarder(params):
    p = vector(params)
    x = c.make_state(p, DT, 40.0)
    out = _run(p, x, 30000)  # 3000 s at constant engine load
    t_out = out[:, c.Y_T_RET_OUT]
    slope_K_per_min = (t_out[-1] - t_out[-600]) / 1.0
    assert abs(slope_K_per_min) < 0.05
    assert params.thermostat_min_degC - 2 < t_out[-1] < params.thermostat_max_degC + 2
    assert 0.0 < out[-1, c.Y_TH_POS] < 1.0  # thermostat regulating


def test_energy_balance_closes(params):
    p = vector(params)
    x = c.make_state(p, DT, 80.0)
    power = 300e3 * (1 + np.sin(np.arange(3000) * 0.01))
    y = np.zeros(c.N_Y)
    u = inputs(c, w_eng_rad_s=140.0, p_eng_w=-30e3, load=0.0, v_mps=20.0, t_amb_degc=20.0)
    for pw in power:
        u[c.U_P_RET_W] = pw
        c.step(x, p, u, DT, y)
    e_in = power.sum() * DT
    stored = c.stored_hx_energy_J(x, p)
    assert x[c.X_E_RET_IN] == pytest.approx(e_in, rel=1e-12)
    assert abs(e_in - x[c.X_E_COOL] - stored) / e_in < 1e-9
    # the coolant really warmed by what it got (minus what the radiator took)
    assert y[c.Y_T_RET_OUT] > 85.0


def _thermostat_loop(params, hysteresis):
    pp = replace(params, thermostat_hysteresis_K=hysteresis, thermostat_tau_s=0.1)
    # heat up with the radiator switched off, cool down with a strong one, so the
    # temperature sweeps slowly through the whole opening range both ways
    heat = vector(replace(pp, radiator_ua_min_W_K=0.0, radiator_ua_ram_W_K_per_mps=0.0, radiator_ua_fan_W_K=0.0))
    cool = vector(replace(pp, radiator_ua_min_W_K=2000.0))
    x = c.make_state(heat, DT, 78.0)
    y = np.zeros(c.N_Y)
    up, down = [], []
    for i in range(12000):
        heating = i < 6000
        c.step(x, heat if heating else cool, inputs(c, p_ret_w=30e3 if heating else 0.0, w_eng_rad_s=140.0), DT, y)
        (up if heating else down).append((y[c.Y_T_RET_OUT], y[c.Y_TH_POS]))
    up, down = np.array(up), np.array(down)
    t_probe = 0.5 * (pp.thermostat_min_degC + pp.thermostat_max_degC)
    assert up[:, 0].max() > pp.thermostat_max_degC and down[:, 0].min() < pp.thermostat_min_degC
    o_up = np.interp(t_probe, up[:, 0], up[:, 1])
    d = down[np.argsort(down[:, 0])]
    o_down = np.interp(t_probe, d[:, 0], d[:, 1])
    return o_up, o_down


def test_thermostat_hysteresis(params):
    o_up, o_down = _thermostat_loop(params, 3.0)
    assert o_down - o_up == pytest.approx(3.0 / (params.thermostat_max_degC - params.thermostat_min_degC), abs=0.08)
    o_up0, o_down0 = _thermostat_loop(params, 0.0)
    assert abs(o_down0 - o_up0) < 0.05


def test_fan_sticks_on_deceleration_then_slows(params):
    p = vector(params)
    x = c.make_state(p, DT, 70.0)  # cold: fan demand is zero
    w_eng = 150.0
    x[c.X_FAN] = 0.9 * p[c.P_IFAN] * w_eng
    out = _run(p, x, 600, w_eng=w_eng)
    fan = out[:, c.Y_FAN]
    stick = int(params.fan_stick_delay_s / DT)
    assert np.allclose(fan[: stick - 1], fan[0], rtol=1e-9)  # slip ratio held (engine speed constant)
    assert fan[stick + 150] < 0.5 * fan[0]  # then it decelerates towards idle slip
    assert fan[-1] == pytest.approx(params.fan_idle_slip_ratio * params.fan_ratio * w_eng, rel=0.05)


def test_ntc_round_trip(params):
    r = c.ntc_resistance(params.ntc_r25_ohm, params.ntc_beta_K, 95.0)
    assert r < params.ntc_r25_ohm  # NTC: lower resistance when hot
    assert c.ntc_temperature(params.ntc_r25_ohm, params.ntc_beta_K, r) == pytest.approx(95.0, abs=1e-9)
