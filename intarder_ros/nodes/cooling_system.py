"""cooling_system: engine cooling circuit with the retarder heat exchanger at 10 Hz.

Inputs: /retarder/state (cumulative retarder energy: the mean power of each
0.1 s period is its difference, so no heat is lost between messages),
/vehicle/state (engine speed, power, load, vehicle speed), /harness/inputs
(ambient temperature).
Outputs: /cooling/state (10 Hz named vector: temperatures, NTC resistance,
heat flows, energies) and /cooling/retarder_outlet_temperature (Temperature).

Restart: with `checkpoint_file` set (`intarder graph` sets it in the run's
output folder), the node saves its whole state (temperatures, lags, duct
delay buffers, energies) after every step (CheckpointFile). A restarted instance
loads it and resumes: in sim time at the step its consumers wait for, so a
kill and restart changes nothing in the result; in real time from the last
saved state. Without a checkpoint it starts at the scenario's initial coolant
temperature.
"""
from __future__ import annotations

import os
import sys

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import JointState, Joy, Temperature

from .. import topics
from ..models import cooling
from ..runtime import cdr, harness_inputs
from ..runtime.graph_node import WARN, Condition
from ..runtime.loop_node import LoopNode, slot_resume
from ..runtime.messages import named_vector, set_stamp
from ..runtime.qos import SLOW_NS
from ..runtime.runner import run

AX = topics.AX
R_E = topics.RETARDER_STATE.index("energy_J")
V = {n: topics.VEHICLE_STATE.index(n) for n in ("engine_rad_s", "engine_power_W", "engine_load", "speed_mps")}
C = {n: i for i, n in enumerate(topics.COOLING_STATE)}


# the most power the retarder's energy may grow by [W]: physical bound (intarder_ros.bounds, _W: five
# times the ~600 kW retarder), so no accepted energy can heat the coolant beyond what it could deliver
P_BOUND_W = 3e6
E_SLACK_J = 1e6  # [J] rounding and start-up slack on top of P_BOUND_W * elapsed time


def parse_energy(msg: JointState) -> float:
    e = float(named_vector(msg, topics.RETARDER_STATE)[R_E])
    if e < 0.0:
        raise ValueError(f"energy_J = {e!r} is negative")
    return e


class EnergyCheck:
    """The retarder's cumulative energy may grow only as fast as a retarder can deliver (P_BOUND_W);
    in sim time (stamps are model time from 0) it is also bounded by P_BOUND_W * t. A drop is
    accepted (a restarted retarder counts from 0; cooling takes no negative power)."""

    def __init__(self, sim_time: bool):
        self.sim_time = sim_time
        self.last: tuple[int, float] | None = None  # (stamp [ns], energy [J]) of the newest accepted

    def __call__(self, msg: JointState) -> float:
        e = parse_energy(msg)
        t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.sim_time and e > P_BOUND_W * t * 1e-9 + E_SLACK_J:
            raise ValueError(f"energy_J = {e:.4g} at t = {t * 1e-9:.1f} s: more than a retarder can deliver "
                             f"({P_BOUND_W:.0e} W for that long)")
        if self.last is not None and t > self.last[0]:
            limit = self.last[1] + P_BOUND_W * (t - self.last[0]) * 1e-9 + E_SLACK_J
            if e > limit:
                raise ValueError(f"energy_J jumped from {self.last[1]:.4g} to {e:.4g} in {(t - self.last[0]) * 1e-9:.3f} s:"
                                 f" more than a retarder can deliver ({P_BOUND_W:.0e} W)")
        if self.last is None or t > self.last[0]:
            self.last = (t, e)
        return e


def parse_vehicle(msg: JointState) -> np.ndarray:
    v = named_vector(msg, topics.VEHICLE_STATE)
    out = np.array([v[V["engine_rad_s"]], v[V["engine_power_W"]], v[V["engine_load"]], v[V["speed_mps"]]])
    if not (0.0 <= out[0] <= 500.0 and -2e6 <= out[1] <= 2e6 and 0.0 <= out[2] <= 1.5 and -50 <= out[3] <= 50):
        raise ValueError(f"vehicle state out of range: {out.tolist()}")
    return out


CKPT_MAGIC = b"intarder cooling checkpoint 2\n"


class CheckpointFile:
    """The node's state after its newest steps, in two slots of one file written in turn: each save writes
    one slot in place (one pwrite of a buffer made once: the whole state is 9,000 floats, and a new file
    renamed over the old one at every step was 16 % of a composed sim-time run's thread). A slot starts and
    ends with its step number: a save cut short by a kill leaves it unequal, and the other slot (the step
    before, not yet published when the kill came) is what a restart reads."""

    def __init__(self, path: str, nx: int, ny: int):
        self.path, self.nx, self.ny = path, nx, ny
        self.buf = np.empty(5 + nx + ny)  # k, e_prev, nx, ny, x, y, k
        self.fd: int | None = None
        self.slot = 0

    def save(self, k: int, x: np.ndarray, y: np.ndarray, e_prev: float) -> None:
        if self.fd is None:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
            self._write_slots(((-1, x, y, 0.0), (-1, x, y, 0.0)))
        self._write(self.slot, (k, x, y, e_prev))
        self.slot ^= 1

    def _write_slots(self, states) -> None:
        os.pwrite(self.fd, CKPT_MAGIC, 0)
        for i, st in enumerate(states):
            self._write(i, st)

    def _write(self, slot: int, state: tuple) -> None:
        k, x, y, e = state
        b, nx = self.buf, self.nx
        b[0], b[1], b[2], b[3], b[-1] = k, e, nx, self.ny, k
        b[4:4 + nx], b[4 + nx:-1] = x, y
        os.pwrite(self.fd, b.data, len(CKPT_MAGIC) + slot * b.nbytes)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def write_checkpoint(path: str, now: tuple, prev: tuple) -> None:
    """A checkpoint holding the states (k, x, y, e_prev) after step k (now) and after the step before."""
    f = CheckpointFile(path, now[1].size, now[2].size)
    f.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
    f._write_slots((prev, now))
    f.close()


def read_checkpoint(path: str, x_shape: tuple, y_shape: tuple) -> dict:
    """{step: (x, y, e_prev)} from a checkpoint file's complete slots; {} if it does not fit these state sizes."""
    data = open(path, "rb").read()
    if not data.startswith(CKPT_MAGIC):
        raise ValueError("not a cooling checkpoint")
    a = np.frombuffer(data, dtype=float, offset=len(CKPT_MAGIC))
    n = 5 + x_shape[0] + y_shape[0]
    if a.size != 2 * n:
        return {}
    out = {}
    for slot in (a[:n], a[n:]):
        k, nx = slot[0], x_shape[0]
        if k < 0 or k != slot[-1] or (int(slot[2]), int(slot[3])) != (x_shape[0], y_shape[0]):
            continue  # never written, or a save cut short
        x, y = slot[4:4 + nx].copy(), slot[4 + nx:-1].copy()
        if np.all(np.isfinite(x)):
            out[int(k)] = (x, y, float(slot[1]))
    return out


class CoolingSystem(LoopNode):
    model_sections = (("cooling", "model"),)
    restart_only = ("max_delay_s", "substeps")
    period_ns = SLOW_NS
    consumers = (("/retarder/command", slot_resume),)

    def __init__(self, **node_kwargs):
        super().__init__("cooling_system", **node_kwargs)
        self.dt = SLOW_NS * 1e-9
        sc = self.load_scenario()
        self.t0 = sc.initial_coolant_degC if sc else 80.0
        self.ambient0 = sc.ambient_degC if sc else 20.0
        p = self.vectors["cooling"]
        self.x = cooling.make_state(p, self.dt, self.t0)
        self.y = cooling.initial_outputs(p, self.t0)
        self.u = np.zeros(cooling.N_U)  # the step's inputs, filled every step (no engine-brake heat here)
        self.e_prev = None
        self.t_prev_ns = None
        self.pub_state = self.loop_publisher(JointState, "/cooling/state")
        self.pub_temp = self.loop_publisher(Temperature, "/cooling/retarder_outlet_temperature")
        self.inputs.add("/retarder/state", JointState, EnergyCheck(self.sim_time),
                        raw_layout=cdr.named_layout(topics.RETARDER_STATE))
        self.inputs.add("/vehicle/state", JointState, parse_vehicle, raw_layout=cdr.named_layout(topics.VEHICLE_STATE))
        self.inputs.add("/harness/inputs", Joy, harness_inputs.parse, default=harness_inputs.default_inputs(self.ambient0))
        self.declare_parameter("checkpoint_file", "", ParameterDescriptor(
            description="file for the state checkpoint ('' = none); a restarted node resumes from it", read_only=True))
        self._ckpt_file: CheckpointFile | None = None
        self._load_checkpoint()
        self.start()

    def _load_checkpoint(self) -> None:
        """Load the checkpoint: the states after its last step k and after k - 1 (a kill
        between saving and publishing step k leaves the consumers waiting for k)."""
        path = self.get_parameter("checkpoint_file").value
        self._ckpt = {}
        if not path or not os.path.exists(path):
            return
        try:
            self._ckpt = read_checkpoint(path, self.x.shape, self.y.shape)
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"checkpoint {path} unreadable ({exc}); starting fresh")
            return
        if not self._ckpt:
            self.get_logger().error(f"checkpoint {path} does not fit this parameter set; starting fresh")
            return
        k = max(self._ckpt)
        self.x, self.y, self.e_prev = self._ckpt[k]
        self.get_logger().warning(f"restarted from checkpoint {path} (steps {sorted(self._ckpt)})")

    def _save_checkpoint(self, k: int) -> None:
        path = self.get_parameter("checkpoint_file").value
        if not path:
            return
        if self._ckpt_file is None:
            self._ckpt_file = CheckpointFile(path, self.x.size, self.y.size)
        try:
            self._ckpt_file.save(k, self.x, self.y, self.e_prev if self.e_prev is not None else 0.0)
        except OSError as exc:
            self.health.set(Condition.NODE, WARN, f"checkpoint not written: {exc}")

    def destroy_node(self):
        if self._ckpt_file is not None:
            self._ckpt_file.close()
        super().destroy_node()

    def rejoining(self):
        return bool(self._ckpt) and max(self._ckpt) > 0

    def on_resume(self, k):
        if k == 0:
            if self._ckpt:  # a fresh run: a checkpoint left from another run does not apply
                p = self.vectors["cooling"]
                self.x = cooling.make_state(p, self.dt, self.t0)
                self.y = cooling.initial_outputs(p, self.t0)
                self.e_prev = None
            return
        if k in self._ckpt:  # the saved state after exactly step k: continue as if never stopped
            self.x, self.y, self.e_prev = (a.copy() if hasattr(a, "copy") else a for a in self._ckpt[k])
        else:  # otherwise the newest saved state, with the energy from the retarder's history
            self.get_logger().warning(f"no checkpoint of step {k} (have {sorted(self._ckpt)}): state approximate")
            self.e_prev = self.inputs.at("/retarder/state", k * SLOW_NS)

    def required(self, m):
        return {"/retarder/state": m * SLOW_NS, "/vehicle/state": m * SLOW_NS,
                "/harness/inputs": (m - 1) * SLOW_NS}

    def tick(self):
        # real time: mean power from the energy difference over the actual interval
        e = self.inputs.latest.get("/retarder/state")
        now = self.ros_now_ns()
        if e is not None and self.e_prev is not None and self.t_prev_ns is not None:
            self._p_real = (e - self.e_prev) / max((now - self.t_prev_ns) * 1e-9, 1e-3)
        else:
            self._p_real = 0.0
        if e is not None:
            self.e_prev, self.t_prev_ns = e, now
        super().tick()

    def warm_up(self):
        u = np.zeros(cooling.N_U)
        u[cooling.U_W_ENG_RAD_S], u[cooling.U_T_AMB_DEGC] = 100.0, 20.0
        cooling.step(self.x.copy(), self.vectors["cooling"], u, self.dt, self.y.copy())

    def step(self, m, v):
        e = v["/retarder/state"]
        if self.sim_time:
            if self.e_prev is None:
                self.e_prev = self.inputs.at("/retarder/state", (m - 1) * SLOW_NS) or 0.0
            p_ret = (e - self.e_prev) / self.dt
            self.e_prev = e
        else:
            p_ret = self._p_real
        w_eng, p_eng, load, speed = v["/vehicle/state"]
        amb = v["/harness/inputs"][AX["ambient_degC"]]
        u = self.u
        u[cooling.U_P_RET_W], u[cooling.U_W_ENG_RAD_S], u[cooling.U_P_ENG_W] = max(p_ret, 0.0), w_eng, p_eng
        u[cooling.U_LOAD], u[cooling.U_V_MPS], u[cooling.U_T_AMB_DEGC] = load, speed, amb
        cooling.step(self.x, self.vectors["cooling"], u, self.dt, self.y)

    def publish(self, k, t_ns):
        if k > 0 and (self.sim_time or k % 10 == 0):
            self._save_checkpoint(k)
        self.pub_state.publish(cdr.named_vector(topics.COOLING_STATE, self.y, t_ns))
        t = Temperature()
        set_stamp(t, t_ns)
        t.header.frame_id = "retarder_outlet"
        t.temperature = float(self.y[cooling.Y_T_RET_OUT])
        self.pub_temp.publish(t)

    def update_diagnostics(self):
        self.health.values["retarder outlet [degC]"] = f"{self.y[cooling.Y_T_RET_OUT]:.2f}"


def main(args=None):
    return run(CoolingSystem, args)


if __name__ == "__main__":
    sys.exit(main())
