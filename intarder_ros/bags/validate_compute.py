"""Computation of `intarder validate`: open-loop replays of one model from the recorded inputs
(lockstep order, see :mod:`intarder_ros.bags.validate`) and the comparison with its recorded outputs."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validate_io import (
    ReplayParams,
    Series,
    at_origin,
    hold,
)
from .validate_spec import (
    CS,
    FAST_NS,
    HI,
    RJ,
    RS,
    SLOW_NS,
    SPECS,
    VJ,
    VS,
    ModelSpec,
    Source,
    ValidationError,
)

# --------------------------------------------------------------------------
# replays
# --------------------------------------------------------------------------

def _steps(series: dict[str, Series], spec: ModelSpec) -> np.ndarray:
    """Step numbers 1..K up to the last recorded primary output."""
    last = int(series[spec.outputs[spec.primary].topic].stamps[-1])
    k_last = last // spec.dt_ns
    if k_last < 2:
        raise ValidationError(f"the record is too short: the last {spec.outputs[spec.primary].topic} message is "
                              f"at {last * 1e-9:.3f} s, less than two model steps of {spec.dt_ns * 1e-9:g} s")
    return np.arange(1, k_last + 1, dtype=np.int64)


def replay_retarder(series, rp: ReplayParams, notes: dict) -> tuple[np.ndarray, dict]:
    from intarder_ros.sim import openloop

    spec = SPECS["retarder"]
    k = _steps(series, spec)
    t_in = (k - 1) * FAST_NS  # step k uses the command and shaft speed of step k-1
    fills = notes.setdefault("inputs_filled", {})
    ins = {n: hold(series[s.topic], s.column, t_in, fills, n) for n, s in spec.inputs.items()}
    out = openloop.replay_retarder(openloop.RETARDER_DT_S * k, ins["ip_A"], ins["ib"], rp.air_pressure_bar,
                                   ins["w_ds_rad_s"], params=rp.params, interp="hold")
    return k * FAST_NS, out


def driver_at_slot_end(s: Series, column: str, t_ns: np.ndarray) -> np.ndarray:
    """The driver output recorded at the end of each step's 10 Hz slot (see the module doc).

    The stamp-0 sample is the node's initial value (no driver step yet) and is not used.
    """
    x = s.col(column)
    ok = np.isfinite(x) & (s.stamps > 0)
    st, x = s.stamps[ok], x[ok]
    if x.size == 0:
        raise ValidationError(f"{s.topic}: no {column!r} after the start")
    i = np.searchsorted(st, t_ns, side="left")
    return x[np.clip(i, 0, x.size - 1)]


def replay_vehicle(series, rp: ReplayParams, notes: dict) -> tuple[np.ndarray, dict]:
    from intarder_ros.models import vehicle
    from intarder_ros.models.params import vector
    from intarder_ros.sim import openloop

    spec = SPECS["vehicle"]
    k = _steps(series, spec)
    t_end = k * FAST_NS
    t_in = t_end - FAST_NS
    fills = notes.setdefault("inputs_filled", {})
    vs, vj = series[VS], series[VJ]
    accel = driver_at_slot_end(vs, "accelerator", t_end)
    brake = driver_at_slot_end(vs, "service_brake", t_end)
    gear = driver_at_slot_end(vs, "gear_request", t_end)
    grade = hold(series[HI], "grade_rad", t_in, fills, "grade_rad")
    m_ret = hold(series[RJ], "driveshaft.effort", t_in, fills, "retarder_torque_ds_Nm")
    v0 = at_origin(vj, "vehicle.velocity")
    if v0 is None and "speed_mps" in vs.columns:
        v0 = at_origin(vs, "speed_mps")
    if v0 is None:
        v0 = float(vj.col("vehicle.velocity")[np.isfinite(vj.col("vehicle.velocity"))][0])
        notes["initial_speed"] = f"no message at t = 0: the first recorded speed ({vj.stamps[0] * 1e-9:.3f} s)"
    p = vector(rp.params)
    g0 = at_origin(vs, "gear") if "gear" in vs.columns else None
    g0 = float(g0) if g0 is not None and g0 >= 1 else float(vehicle.choose_gear(p, v0))
    notes["initial_state"] = {"speed_mps": v0, "gear": g0}
    # a leading sample half a step before the first step end carries the initial
    # gear (replay_vehicle starts in gear[0]); no step consumes it
    t_s = np.concatenate(([0.5 * openloop.VEHICLE_DT_S], openloop.VEHICLE_DT_S * k))

    def lead(a, first):
        return np.concatenate(([first], a))

    out = openloop.replay_vehicle(t_s, lead(accel, accel[0]), lead(brake, brake[0]), lead(gear, g0),
                                  lead(grade, grade[0]), lead(m_ret, m_ret[0]), v0, params=p, interp="hold")
    return t_end, {n: v[1:] for n, v in out.items()}


COOLING_EPS_S = 1e-8  # see replay_cooling


def replay_cooling(series, rp: ReplayParams, notes: dict) -> tuple[np.ndarray, dict]:
    from intarder_ros.sim import openloop

    spec = SPECS["cooling"]
    m = _steps(series, spec)
    t_end = m * SLOW_NS
    fills = notes.setdefault("inputs_filled", {})
    rs, vs = series[RS], series[VS]
    e_now = hold(rs, "energy_J", t_end, fills, "energy_J")
    e_prev = hold(rs, "energy_J", t_end - SLOW_NS)
    p_ret = np.maximum((e_now - e_prev) / openloop.COOLING_DT_S, 0.0)  # the node's mean power of the period
    veh = {n: hold(vs, s.column, t_end, fills, n) for n, s in spec.inputs.items() if s.topic == VS}
    amb = hold(series[HI], "ambient_degC", t_end - SLOW_NS, fills, "ambient_degC")
    t0 = at_origin(series[CS], "retarder_outlet_degC")
    if t0 is None:
        cs = series[CS]
        t0 = float(cs.col("retarder_outlet_degC")[0])
        notes["initial_temperature"] = f"no /cooling/state at t = 0: the first one ({cs.stamps[0] * 1e-9:.3f} s)"
    notes["initial_state"] = {"temperature_degC": t0}
    # Two samples per step, at its start (+ COOLING_EPS_S) and its end, both with the
    # step's values: replay_cooling's mean power over the step (trapezoidal) is then
    # the recorded one to a relative 5e-8 of a step-to-step change, and the other
    # inputs, held at the step's end, are the ones the node used.
    te = openloop.COOLING_DT_S * m
    t_s = np.column_stack((te - openloop.COOLING_DT_S + COOLING_EPS_S, te)).ravel()

    def rep(a):
        return np.repeat(a, 2)

    out = openloop.replay_cooling(t_s, rep(p_ret), rep(veh["engine_speed_rad_s"]), rep(veh["engine_power_W"]),
                                  rep(veh["engine_load"]), rep(veh["vehicle_speed_mps"]), rep(amb), t0,
                                  params=rp.params, interp="hold")
    return t_end, {n: v[1::2] for n, v in out.items()}


REPLAYS = {"retarder": replay_retarder, "vehicle": replay_vehicle, "cooling": replay_cooling}


# --------------------------------------------------------------------------
# comparison
# --------------------------------------------------------------------------

@dataclass
class Compared:
    name: str
    source: Source
    unit: str
    rate_hz: float
    t_s: np.ndarray
    recorded: np.ndarray
    replayed: np.ndarray

    @property
    def error(self) -> np.ndarray:
        return self.replayed - self.recorded

    def figures(self) -> dict:
        e = self.error
        i = int(np.argmax(np.abs(e)))
        rec_rms = float(np.sqrt(np.mean(self.recorded ** 2)))
        rms = float(np.sqrt(np.mean(e ** 2)))
        return {
            "topic": self.source.topic, "column": self.source.column, "unit": self.unit,
            "rate_hz": self.rate_hz, "samples": int(e.size),
            "rms_error": rms, "max_abs_error": float(abs(e[i])), "t_max_abs_error_s": float(self.t_s[i]),
            "mean_error": float(np.mean(e)),
            "recorded_rms": rec_rms, "recorded_min": float(np.min(self.recorded)),
            "recorded_max": float(np.max(self.recorded)),
            "replayed_rms": float(np.sqrt(np.mean(self.replayed ** 2))),
            "relative_rms_error": rms / rec_rms if rec_rms > 0 else None,
        }


def compare(series, model: str, t_end_ns: np.ndarray, out: dict) -> list[Compared]:
    """Each model output against its recorded samples (stamps after the origin, within the replay)."""
    from intarder_ros.bags.units import unit_for

    result = []
    for name, src in SPECS[model].outputs.items():
        s = series.get(src.topic)
        if s is None or src.column not in s.columns or name not in out:
            continue
        x = s.col(src.column)
        sel = (s.stamps > 0) & (s.stamps <= t_end_ns[-1]) & np.isfinite(x)
        st = s.stamps[sel]
        if st.size == 0:
            continue
        j = np.searchsorted(t_end_ns, st, side="right") - 1
        ok = j >= 0
        st, j = st[ok], j[ok]
        rate = 1e9 / float(np.median(np.diff(st))) if st.size > 1 else 0.0
        result.append(Compared(name, src, unit_for(src.topic, s.msgtype, src.column), round(rate, 3),
                               st * 1e-9, x[sel][ok], np.asarray(out[name])[j]))
    return result


