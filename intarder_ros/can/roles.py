"""The two bus roles of the gateway, each on one python-can bus.

- :class:`PlantSide` (a real or virtual retarder ECU is attached): sends what
  the vehicle sends (CCVS1, EEC1, ET1, ETC1, ETC2, EBC1, TSC1, HILIO from the
  HIL host) from SI values given to :meth:`PlantSide.update`, and turns the
  ECU's ERC1 and the I/O box's HILIO frames into a retarder command
  (:meth:`PlantSide.command`). ECU silence zeroes the command. When the
  config lists it, the plant is also the engine retarder (the engine brake,
  Retarder - Engine, SA 0x0F): its ERC1 from :meth:`PlantSide.update_engine_brake`,
  its RC on request, and TSC1 addressed to it as :meth:`PlantSide.engine_brake_request`.
- :class:`EcuSide` (virtual ECU): sends ERC1, RF and the I/O box's HILIO from
  the controller emulator's outputs (:meth:`EcuSide.update`), reads the
  vehicle frames into SI values (:meth:`EcuSide.inputs`), reads TSC1 torque
  limits addressed to it and answers a Request for RC (PGN 65249) with the
  transport protocol.

The machinery (threads, guarded send, receive path, status) is in role_runtime.py, the status types in status.py.
The public methods are thread-safe and cheap: `update()` stores values,
`command()` / `inputs()` read them.

Signs: J1939 reports retarder torque as negative percent. The roles speak
positive *braking* percent (60 means 60 % of the reference torque SPN 556
retarding) and negate at the edge.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import can

from .. import units
from .config import ConfigError
from .ignition import SIGNAL as IGNITION
from .ignition import IgnitionSwitch
from .role_runtime import Role


@dataclass(frozen=True)
class RetarderCommand:
    """PlantSide output: what the ECU commands, in SI / positive braking percent.

    `ip_A` [A] proportional valve current and `ib` (0/1) booster valve, both
    zero unless `valid` (ERC1 and HILIO from the I/O box fresh and Ip available);
    `reason` says why not: "silent" (ERC1 or the box's HILIO older than the timeout),
    "not available" (the box has sent Ip as not available / error for longer than
    its not_available_s, with not_available: safe), "bus lost".
    """

    ip_A: float
    ib: int
    valid: bool
    actual_braking_pct: float | None = None  # SPN 520, negated
    intended_braking_pct: float | None = None  # SPN 1085, negated
    max_available_pct: float | None = None  # SPN 1717, negated
    driver_demand_pct: float | None = None  # SPN 1715, negated
    torque_mode: int | None = None  # SPN 900
    oil_temp_degC: float | None = None  # SPN 120 from RF
    overheat: bool | None = None  # SPN 5346 from RF (the retarder's overheat indicator)
    reference_torque_Nm: float | None = None  # SPN 556 from RC, after request_retarder_config()
    ecu_age_s: float | None = None  # since the last ERC1
    io_age_s: float | None = None  # since the last HILIO from the I/O box
    reason: str = ""  # why the command is zero ("" while valid): silent, not available, bus lost


@dataclass(frozen=True)
class VehicleInputs:
    """EcuSide output: the vehicle as the virtual ECU sees it (None: stale or not available)."""

    speed_mps: float | None = None  # CCVS1 SPN 84 [m/s]
    driveshaft_rad_s: float | None = None  # ETC1 SPN 191 [rad/s]
    engine_rad_s: float | None = None  # EEC1 SPN 190 [rad/s]
    engine_torque_pct: float | None = None  # EEC1 SPN 513 [%]
    gear: int | None = None  # ETC2 SPN 523 (0 neutral, negative reverse)
    coolant_degC: float | None = None  # ET1 SPN 110 [degC]
    brake_pedal: float | None = None  # EBC1 SPN 521 [0..1]
    brake_switch: bool | None = None  # CCVS1 SPN 597
    ntc_ohm: float | None = None  # HILIO from the HIL host: coolant NTC resistance [Ohm]
    retarder_limit_pct: float | None = None  # TSC1 limit in braking % (0 disables); None: no limit
    lever_pct: float | None = None  # HILIO from the HIL host: the stalk position at the ECU's lever input [%]
    set_speed_mps: float | None = None  # CCVS1 SPN 86: the Bremsomatic set speed [m/s] (0: off)
    all_fresh: bool = False  # every watched message arrived within its timeout
    stale: tuple = ()  # names of watched messages that are stale


def _neg(x):
    return -float(x)


def _flag(x):
    return int(bool(x))


class PlantSide(Role):
    """The emulated truck around a retarder ECU (see the module docstring).

    Call :meth:`update` with the vehicle state whenever it changes (any rate,
    it only stores), :meth:`command` for the ECU's command (any rate), and
    :meth:`status` for diagnostics.
    """

    ROLE = "plant"
    UPDATE_MAP = {  # SI input -> [(message, signal, SI-to-DBC-unit function)]
        "speed_mps": [("CCVS1", "WheelBasedVehicleSpeed", lambda v: units.mps_to_kmh(abs(v)))],
        "driveshaft_rad_s": [("ETC1", "OutputShaftSpeed", lambda w: units.rad_s_to_rpm(abs(w)))],
        "engine_rad_s": [("EEC1", "EngineSpeed", lambda w: units.rad_s_to_rpm(abs(w)))],
        "engine_torque_pct": [("EEC1", "ActualEnginePercentTorque", float)],
        "gear": [("ETC2", "CurrentGear", lambda g: float(round(g))),
                 ("ETC2", "SelectedGear", lambda g: float(round(g))),
                 ("ETC1", "DrivelineEngaged", lambda g: 0 if round(g) == 0 else 1)],
        "gear_ratio": [("ETC2", "ActualGearRatio", float)],
        "coolant_degC": [("ET1", "EngineCoolantTemperature", float)],
        "brake_pedal": [("EBC1", "BrakePedalPosition", lambda x: 100.0 * x),
                        ("CCVS1", "BrakeSwitch", lambda x: 1 if x > 0 else 0)],
        "brake_switch": [("CCVS1", "BrakeSwitch", _flag)],
        "ntc_ohm": [("HILIO", "CoolantSensorResistance", float)],
        # what a driver sets, for an ECU on its own side of the bus: the stalk position the I/O box
        # presents at the ECU's lever input, and the Bremsomatic set speed (CCVS1 SPN 86; 0 = off)
        "lever_pct": [("HILIO", "LeverPosition", lambda x: float(round(x)))],
        "set_speed_mps": [("CCVS1", "CruiseControlSetSpeed", lambda v: float(round(units.mps_to_kmh(v))))],
    }

    READS = {  # what command(), engine_brake_request() and retarder_config() use of each RX message
        "ERC1": ("RetarderTorqueMode", "ActualRetarderPercentTorque", "IntendedRetarderPercentTorque",
                 "ActualMaxAvailableRetarderPercentTorque", "DriversDemandRetarderPercentTorque"),
        "HILIO": ("ProportionalValveCurrent", "BoosterValve"),
        "RF": ("HydraulicRetarderOilTemperature", "RetarderOverheatIndicator"),
        "TSC1": ("OverrideControlMode", "RequestedTorqueLimit"),
    }
    ENGINE_RETARDER = "EngineRetarder"  # DBC node of the engine brake (SA 0x0F)

    def __init__(self, bus, config=None, **kwargs):
        super().__init__(bus, config, **kwargs)
        erc1 = self._rx_slot("ERC1")
        self._ecu_address = erc1.sa if erc1 is not None and erc1.sa is not None else 0x10
        self._rc: dict | None = None
        self._rc_pgn = self.codec.pgn("RC")
        self._rc_payload = self.codec.encode("RC", self.config.rc) if self.config.rc else None
        er = self.config.nodes.get(self.ENGINE_RETARDER)
        self._eb_address = er.address if er is not None else None
        self._eb_request_pct: float | None = None
        self._eb_request_sa: int | None = None
        self._eb_request_at: float | None = None

    def _init_values(self) -> None:
        self.ignition = IgnitionSwitch(self.config.ignition_off_s if "HILIO" in self._tx else 0.0)
        if self.ignition.switched:  # terminal 15 off from the first frame (ignition.py)
            self._tx["HILIO"].values[IGNITION] = self.ignition.initial
        if "TSC1" in self._tx:
            self._tx["TSC1"].values.update(OverrideControlMode=0, OverrideControlModePriority=3)
        if "ERC1" in self._tx:  # the engine retarder: nothing requested yet
            self._tx["ERC1"].values.update(RetarderTorqueMode=0, ActualRetarderPercentTorque=0.0,
                                           IntendedRetarderPercentTorque=0.0)

    def start(self):
        """Start as Role.start(); terminal 15 (when switched) is off from the first frame, on after ignition_off_s."""
        super().start()
        with self._lock:
            self.ignition.begin(self._clock())
        return self

    def _service_tick(self, now: float) -> None:
        if self.ignition.due(now):
            self._set_signal("HILIO", IGNITION, 1)
            self.ignition.turned_on(now)
            for slot in self._rx.values():  # the ECU is judged from its power-on: its cycle figures too
                slot.cycles = slot.cycles.fresh()

    def ignition_record(self) -> dict:
        """Terminal 15: `state` (not switched, off, on), `off_s` [s], `on_age_s` [s] (since it went on; None
        before), `frames_while_off` (ERC1 from the ECU while off, after the grace), `warnings` (the ECU did not
        power down, its first frames after on were not at power-on defaults), `ready` (judge from now on)."""
        with self._lock:
            ig = self.ignition
            return {"state": ig.state, "off_s": ig.off_s, "ready": ig.ready,
                    "on_age_s": None if ig.on_at is None else self._clock() - ig.on_at,
                    "frames_while_off": ig.frames_while_off, "warnings": list(ig.warnings)}

    @property
    def engine_brake_reference_torque_Nm(self) -> float | None:
        """SPN 556 of the engine retarder's RC (config `rc`): what 100 % in its ERC1 means [Nm]."""
        ref = self.config.rc.get("ReferenceRetarderTorque")
        return float(ref) if ref else None

    def update_engine_brake(self, *, actual_torque_Nm=None, intended_torque_Nm=None,
                            max_available_Nm=None, torque_mode=None) -> int:
        """Store the engine brake's state for its ERC1 from SA 0x0F (positive braking torques [Nm],
        divided by the RC reference torque, sent negated). A no-op unless the config lists
        ERC1 from EngineRetarder under `tx`. Returns the number of values accepted."""
        if "ERC1" not in self._tx or self._tx["ERC1"].sender != self.ENGINE_RETARDER:
            return 0
        ref = self.engine_brake_reference_torque_Nm
        if not ref:
            raise TypeError("engine-brake torques need rc.ReferenceRetarderTorque in the plant config")
        targets = {"actual_torque_Nm": "ActualRetarderPercentTorque",
                   "intended_torque_Nm": "IntendedRetarderPercentTorque",
                   "max_available_Nm": "ActualMaxAvailableRetarderPercentTorque"}
        values = dict(actual_torque_Nm=actual_torque_Nm, intended_torque_Nm=intended_torque_Nm,
                      max_available_Nm=max_available_Nm)
        accepted = 0
        with self._lock:
            for key, value in values.items():
                if value is None:
                    continue
                if self._store(key, value, [("ERC1", targets[key], lambda nm: -100.0 * float(nm) / ref)]):
                    accepted += 1
            if torque_mode is not None and self._store("torque_mode", torque_mode,
                                                       [("ERC1", "RetarderTorqueMode", int)]):
                accepted += 1
        return accepted

    def engine_brake_request(self) -> float | None:
        """The braking % [0..125] a controller asks of the engine retarder by TSC1 to its
        address (torque control or torque limit), None when there is none or it is stale."""
        with self._lock:
            slot = self._rx_slot("TSC1")
            if self._eb_request_at is None or slot is None:
                return None
            if self._clock() - self._eb_request_at > slot.timeout_s:
                return None
            return self._eb_request_pct

    def update(self, *, speed_mps=None, driveshaft_rad_s=None, engine_rad_s=None, engine_torque_pct=None,
               gear=None, gear_ratio=None, coolant_degC=None, brake_pedal=None, brake_switch=None,
               ntc_ohm=None, lever_pct=None, set_speed_mps=None) -> int:
        """Store the vehicle state (None: unchanged); J1939 scaling is done here.

        speed_mps [m/s] (magnitude), driveshaft_rad_s and engine_rad_s [rad/s],
        engine_torque_pct [%], gear (0 neutral, negative reverse), gear_ratio [-],
        coolant_degC [degC] (engine coolant, ET1), brake_pedal [0..1] (also sets
        the brake switch unless brake_switch is given), ntc_ohm [Ohm] (the
        retarder coolant NTC resistance the I/O box shall present), lever_pct [%] (the stalk
        position the box presents at the ECU's lever input, HILIO) and set_speed_mps [m/s] (the
        Bremsomatic set speed, CCVS1 SPN 86 in whole km/h; 0 = off).

        Non-finite or out-of-range values are rejected and counted
        (tx_rejected_nan / tx_rejected_range); the last good value stays.
        Returns the number of values accepted.
        """
        return self._update(dict(
            speed_mps=speed_mps, driveshaft_rad_s=driveshaft_rad_s, engine_rad_s=engine_rad_s,
            engine_torque_pct=engine_torque_pct, gear=gear, gear_ratio=gear_ratio, coolant_degC=coolant_degC,
            brake_pedal=brake_pedal, brake_switch=brake_switch, ntc_ohm=ntc_ohm, lever_pct=lever_pct,
            set_speed_mps=set_speed_mps))

    def set_retarder_limit(self, limit_pct: float | None) -> bool:
        """TSC1 to the retarder: limit braking to `limit_pct` [%] (0 disables), None releases."""
        if "TSC1" not in self._tx:
            return False
        if limit_pct is None:
            with self._lock:
                self._set_signal("TSC1", "OverrideControlMode", 0)
                self._set_signal("TSC1", "RequestedTorqueLimit", None)
            return True
        if not math.isfinite(float(limit_pct)):
            self._count("tx_rejected_nan", f"retarder limit {limit_pct}")
            return False
        if not 0.0 <= limit_pct <= 125.0:
            self._count("tx_rejected_range", f"retarder limit {limit_pct} outside 0..125 %")
            return False
        with self._lock:
            self._set_signal("TSC1", "OverrideControlMode", 3)  # speed/torque limit control
            self._set_signal("TSC1", "RequestedTorqueLimit", -float(limit_pct))
        return True

    def command(self) -> RetarderCommand:
        """The ECU's retarder command; zero (valid=False) when ERC1 or the I/O box is silent, or the box has
        reported Ip as not available for too long (`reason`)."""
        now = self._clock()
        with self._lock:
            erc1, io, rf = self._rx_slot("ERC1"), self._rx_slot("HILIO"), self._rx_slot("RF")
            erc1_ok, io_ok = self._fresh(erc1, now), self._fresh(io, now)
            e = erc1.view(now) if erc1_ok else {}
            io_v = io.view(now) if io_ok else {}
            ip, booster = io_v.get("ProportionalValveCurrent"), io_v.get("BoosterValve")
            reason = ("bus lost" if self._bus_lost is not None else "silent" if not (erc1_ok and io_ok)
                      else "not available" if ip is None else "")
            valid = not reason
            rf_v = rf.view(now) if self._fresh(rf, now) else {}
            oil, hot = rf_v.get("HydraulicRetarderOilTemperature"), rf_v.get("RetarderOverheatIndicator")
            ref = self._rc.get("ReferenceRetarderTorque") if self._rc else None
            return RetarderCommand(
                ip_A=float(ip) if valid else 0.0,
                ib=1 if valid and booster == 1 else 0,
                valid=valid,
                actual_braking_pct=_neg_or_none(e.get("ActualRetarderPercentTorque")),
                intended_braking_pct=_neg_or_none(e.get("IntendedRetarderPercentTorque")),
                max_available_pct=_neg_or_none(e.get("ActualMaxAvailableRetarderPercentTorque")),
                driver_demand_pct=_neg_or_none(e.get("DriversDemandRetarderPercentTorque")),
                torque_mode=e.get("RetarderTorqueMode"),
                oil_temp_degC=oil,
                overheat=None if hot is None else bool(hot),
                reference_torque_Nm=ref,
                ecu_age_s=None if erc1 is None or erc1.last_rx is None else now - erc1.last_rx,
                io_age_s=None if io is None or io.last_rx is None else now - io.last_rx,
                reason=reason,
            )

    def request_retarder_config(self) -> bool:
        """Request RC (PGN 65249) from the retarder; the answer arrives via TP, see retarder_config()."""
        return self.request("RC", self._ecu_address)

    def retarder_config(self) -> dict | None:
        """The last RC received (DBC signal names and units), None before an answer."""
        with self._lock:
            return dict(self._rc) if self._rc else None

    def _tp_accepts(self, pgn: int, sa: int) -> bool:
        return pgn == self._rc_pgn and sa == self._ecu_address  # the retarder's RC, by BAM or RTS/CTS

    def _on_multipacket(self, message: str, values: dict, sa: int) -> None:
        if message == "RC" and sa == self._ecu_address:
            self._rc = values

    def _on_frame(self, message, values, fid) -> None:
        if message in ("ERC1", "HILIO"):  # from the ECU and its I/O box (the slots' senders)
            self.ignition.on_ecu_frame(message, values, self._clock())
            return
        if message == "TSC1" and self._eb_address is not None and fid.da == self._eb_address:
            mode = values.get("OverrideControlMode")
            torque = values.get("RequestedTorqueLimit")
            if mode in (2, 3) and torque is not None:  # torque control / speed-torque limit
                self._eb_request_pct = min(max(-torque, 0.0), 125.0)
            else:
                self._eb_request_pct = None
            self._eb_request_sa = fid.sa
            self._eb_request_at = self._clock()

    def _request_payload(self, message: str) -> bytes | None:
        return self._rc_payload if message == "RC" else None

    def _role_status(self, now, errors, warns) -> None:
        if not self._running:
            return
        erc1, io = self._rx_slot("ERC1"), self._rx_slot("HILIO")
        cmd_ok = self._fresh(erc1, now) and self._fresh(io, now)
        ever = erc1.last_rx is not None or io.last_rx is not None
        if not cmd_ok and (ever or now - self._started_at > self.config.startup_grace_s):
            errors.append("retarder command forced to zero")
            return
        if not cmd_ok:
            return
        ip = "ProportionalValveCurrent"
        if io.view(now).get(ip) is not None:
            return
        age = io.unavailable_for(ip, now)
        if age == math.inf:  # never a number: nothing to hold (the box has not reported Ip yet)
            warns.append("I/O box reports valve current not available: command zero")
        else:
            errors.append(f"HILIO {ip} not available for {age:.2f} s; retarder command forced to zero "
                          "(not available)")


def _neg_or_none(x):
    return None if x is None else -float(x)


class EcuSide(Role):
    """A virtual retarder ECU plus the I/O box at its pins (see the module docstring).

    Call :meth:`update` with the controller emulator's outputs whenever they
    change, :meth:`inputs` for what the vehicle sends, :meth:`status` for
    diagnostics.
    """

    ROLE = "ecu"
    UPDATE_MAP = {
        "ip_A": [("HILIO", "ProportionalValveCurrent", float)],
        "ib": [("HILIO", "BoosterValve", lambda b: 1 if b >= 0.5 else 0)],
        "actual_braking_pct": [("ERC1", "ActualRetarderPercentTorque", _neg)],
        "intended_braking_pct": [("ERC1", "IntendedRetarderPercentTorque", _neg)],
        "driver_demand_pct": [("ERC1", "DriversDemandRetarderPercentTorque", _neg)],
        "max_available_pct": [("ERC1", "ActualMaxAvailableRetarderPercentTorque", _neg)],
        "torque_mode": [("ERC1", "RetarderTorqueMode", int)],
        "brake_light": [("ERC1", "RetarderRequestingBrakeLight", _flag)],
        "oil_temp_degC": [("RF", "HydraulicRetarderOilTemperature", float)],
        "oil_pressure_Pa": [("RF", "HydraulicRetarderPressure", lambda p: p / 1000.0)],
        "overheat": [("RF", "RetarderOverheatIndicator", _flag)],
    }
    READS = {  # what inputs() and the box's echo use of each RX message
        "CCVS1": ("WheelBasedVehicleSpeed", "BrakeSwitch", "CruiseControlSetSpeed"),
        "ETC1": ("OutputShaftSpeed",),
        "EEC1": ("EngineSpeed", "ActualEnginePercentTorque"),
        "ET1": ("EngineCoolantTemperature",),
        "ETC2": ("CurrentGear",),
        "EBC1": ("BrakePedalPosition",),
        "HILIO": ("CoolantSensorResistance", "LeverPosition"),
        "TSC1": ("OverrideControlMode", "RequestedTorqueLimit"),
    }

    def __init__(self, bus, config=None, **kwargs):
        super().__init__(bus, config, **kwargs)
        self._rc_payload = self.codec.encode("RC", self.config.rc) if self.config.rc else None
        self._limits: dict[int, tuple[float | None, float]] = {}  # TSC1 sender SA -> (limit %, received at)

    @property
    def reference_torque_Nm(self) -> float | None:
        """SPN 556 from the RC config: the torque that 100 % in ERC1 means [Nm]."""
        ref = self.config.rc.get("ReferenceRetarderTorque")
        return float(ref) if ref else None

    def update(self, *, ip_A=None, ib=None, actual_braking_pct=None, intended_braking_pct=None,
               driver_demand_pct=None, max_available_pct=None, torque_mode=None, brake_light=None,
               oil_temp_degC=None, oil_pressure_Pa=None, overheat=None,
               actual_torque_Nm=None, intended_torque_Nm=None, max_available_Nm=None) -> int:
        """Store the controller outputs (None: unchanged).

        ip_A [A] proportional valve current, ib booster valve (0/1), the
        braking percentages [%] positive when braking (sent negated, J1939
        sign), or the same as braking torques [Nm] (actual_torque_Nm,
        intended_torque_Nm, max_available_Nm; divided by reference_torque_Nm),
        torque_mode (SPN 900 code), brake_light (bool), oil_temp_degC [degC],
        oil_pressure_Pa [Pa], overheat (bool).
        Non-finite or out-of-range values are rejected and counted.
        Returns the number of values accepted.
        """
        nm = {"actual_braking_pct": actual_torque_Nm, "intended_braking_pct": intended_torque_Nm,
              "max_available_pct": max_available_Nm}
        if any(v is not None for v in nm.values()) and not self.reference_torque_Nm:
            raise TypeError("torques in Nm need rc.ReferenceRetarderTorque in the config")
        pct = {k: None if v is None else 100.0 * v / self.reference_torque_Nm for k, v in nm.items()}
        return self._update(dict(
            ip_A=ip_A, ib=ib,
            actual_braking_pct=actual_braking_pct if actual_braking_pct is not None else pct["actual_braking_pct"],
            intended_braking_pct=(intended_braking_pct if intended_braking_pct is not None
                                  else pct["intended_braking_pct"]),
            driver_demand_pct=driver_demand_pct,
            max_available_pct=max_available_pct if max_available_pct is not None else pct["max_available_pct"],
            torque_mode=torque_mode, brake_light=brake_light, oil_temp_degC=oil_temp_degC,
            oil_pressure_Pa=oil_pressure_Pa, overheat=overheat))

    def inputs(self) -> VehicleInputs:
        """The vehicle values from the bus in SI; a stale message gives None fields."""
        now = self._clock()
        with self._lock:
            def vals(message):
                slot = self._rx_slot(message)
                return slot.view(now) if self._fresh(slot, now) else {}

            ccvs, etc1, eec1, et1, etc2, ebc1, io = (vals(m) for m in
                                                    ("CCVS1", "ETC1", "EEC1", "ET1", "ETC2", "EBC1", "HILIO"))
            stale = tuple(s.message for s in self._rx.values() if s.watch and not self._fresh(s, now))
            gear = etc2.get("CurrentGear")
            pedal = ebc1.get("BrakePedalPosition")
            switch = ccvs.get("BrakeSwitch")
            return VehicleInputs(
                speed_mps=_map(ccvs.get("WheelBasedVehicleSpeed"), units.kmh_to_mps),
                driveshaft_rad_s=_map(etc1.get("OutputShaftSpeed"), units.rpm_to_rad_s),
                engine_rad_s=_map(eec1.get("EngineSpeed"), units.rpm_to_rad_s),
                engine_torque_pct=eec1.get("ActualEnginePercentTorque"),
                gear=None if gear is None else int(gear),
                coolant_degC=et1.get("EngineCoolantTemperature"),
                brake_pedal=None if pedal is None else pedal / 100.0,
                brake_switch=None if switch not in (0, 1) else bool(switch),
                ntc_ohm=io.get("CoolantSensorResistance"),
                retarder_limit_pct=self._tsc1_limit(now),
                lever_pct=io.get("LeverPosition"),
                set_speed_mps=_map(ccvs.get("CruiseControlSetSpeed"), units.kmh_to_mps),
                all_fresh=not stale,
                stale=stale,
            )

    def _on_frame(self, message, values, fid) -> None:
        if message == "HILIO":  # the box presents what the host asks for (its newest valid value); report it back
            ntc = self._rx_slot("HILIO").view(self._clock()).get("CoolantSensorResistance")
            self._set_signal("HILIO", "CoolantSensorResistance", ntc)
        elif message == "TSC1":
            mode = values.get("OverrideControlMode")
            torque = values.get("RequestedTorqueLimit")
            if mode in (2, 3) and torque is not None:  # torque control / speed-torque limit
                limit = min(max(-torque, 0.0), 125.0)
            else:
                limit = None
            self._limits[fid.sa] = (limit, self._clock())  # per sender: one releasing keeps the other's limit

    def _tsc1_limit(self, now: float) -> float | None:
        """The lowest TSC1 braking limit of the senders heard within the TSC1 timeout (None: no limit)."""
        slot = self._rx_slot("TSC1")
        if slot is None:
            return None
        live = [lim for lim, t in self._limits.values() if lim is not None and now - t <= slot.timeout_s]
        return min(live) if live else None

    def _request_payload(self, message: str) -> bytes | None:
        return self._rc_payload if message == "RC" else None

    def _role_status(self, now, errors, warns) -> None:
        pass  # a TSC1 limit is normal operation, not a fault: see inputs().retarder_limit_pct


def _map(x, fn):
    return None if x is None else fn(x)


def make_role(role: str, bus: can.BusABC, config=None, **kwargs) -> Role:
    """PlantSide for "plant", EcuSide for "ecu"."""
    classes = {"plant": PlantSide, "ecu": EcuSide}
    if role not in classes:
        raise ConfigError(f"unknown CAN role {role!r}; use one of {sorted(classes)}")
    return classes[role](bus, config, **kwargs)
