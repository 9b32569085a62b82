"""`intarder ecu` as the ECU's power supply (graph/ecu_program.py), without ROS or processes: the loop's
exit codes (a stop, an ECU that ended by itself, the bus lost while the ECU is off or on) and its lines."""
import can

from intarder_ros.can.bus import BusLost, is_bus_lost
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.ignition import EcuPower
from intarder_ros.exit_codes import ExitCode
from intarder_ros.graph import ecu_program

HOST_HILIO = 0x18FF10E1


class Ecu:
    def __init__(self, code=None):
        self.code, self.killed = code, False

    def poll(self):
        return self.code

    def kill(self):
        self.killed = True


class Bus:
    """Frames to hand out, then (optionally) the bus lost."""

    def __init__(self, frames=(), lose=False):
        self.frames, self.lose = list(frames), lose

    def recv(self, timeout=None):
        if self.frames:
            return self.frames.pop(0)
        if self.lose:
            raise BusLost("connection to ws://127.0.0.1:1/ closed")
        return None


def line(value):
    codec = load_codec()
    data = codec.encode("HILIO", {"CoolantSensorResistance": 1000.0, "LeverPosition": 0.0,
                                  "IgnitionTerminal15": value})
    return can.Message(arbitration_id=HOST_HILIO, is_extended_id=True, data=data)


def supply(bus, ecus, stop_after=None):
    said, stopped = [], []
    power = EcuPower(bus, load_codec(), 0xE1, lambda: ecus.pop(0))
    if stop_after is not None:
        power.step = _counting(power.step, stop_after, stopped)
    code = ecu_program._supply(power, "remote:ws://127.0.0.1:1/", stopped, said.append, is_bus_lost)
    return code, said, power


def _counting(step, n, stopped):
    calls = [0]

    def wrapped(timeout_s=0.1):
        step(timeout_s)
        calls[0] += 1
        if calls[0] >= n:
            stopped.append(2)
    return wrapped


def test_bus_lost_while_the_ecu_is_off_is_exit_6_naming_the_bus():
    first = Ecu()
    code, said, power = supply(Bus([None, line(0), None], lose=True), [first])  # on, off, then lost
    assert code == ExitCode.CAN_LINK and first.killed and power.ecu is None
    assert said[-1].startswith("intarder ecu: CAN bus remote:ws://127.0.0.1:1/ lost: ")


def test_an_ecu_that_ends_by_itself_ends_the_program_with_its_code():
    code, said, _ = supply(Bus(), [Ecu(code=ExitCode.CAN_LINK)])
    assert code == ExitCode.CAN_LINK and said == []  # the ECU's own log named the reason


def test_off_then_on_starts_a_new_ecu_and_a_stop_is_exit_0():
    first, second = Ecu(), Ecu()
    code, said, power = supply(Bus([None, line(0), None, line(1)]), [first, second], stop_after=6)
    assert code == ExitCode.OK and first.killed and power.ecu is second and power.boots == 2
    assert said == ["intarder ecu: ignition (terminal 15) off: the ECU is powered down",
                    "intarder ecu: ignition (terminal 15) on: the ECU starts afresh"]


def test_a_bad_ecu_config_is_one_line_before_anything_starts(tmp_path):
    import pytest
    import yaml

    from intarder_ros.can.config import load_config_file

    data = load_config_file()
    data["roles"]["ecu"]["ignition_off_s"] = 1.0  # the plant's key
    data["dbc"] = str(__import__("intarder_ros.paths", fromlist=["config_dir"]).config_dir() / data["dbc"])
    bad = tmp_path / "ecu.yaml"
    bad.write_text(yaml.safe_dump(data))
    (tmp_path / "broken.yaml").write_text("roles: [")
    for cfg, what in ((bad, "ignition_off_s is the plant's"), (tmp_path / "none.yaml", "No such file"),
                      (tmp_path / "broken.yaml", "not YAML")):
        with pytest.raises(ValueError, match=what):
            ecu_program.check_config(str(cfg))
    said = []
    assert ecu_program.run_ecu("remote:ws://127.0.0.1:1/", config=str(bad), say=said.append) == ExitCode.BAD_INPUT
    assert len(said) == 1 and said[0].startswith("intarder ecu: error: ") and "ignition_off_s" in said[0]
