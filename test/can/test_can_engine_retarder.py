"""The engine retarder (the engine brake, Retarder - Engine, SA 0x0F) on the plant side:
its ERC1 only when configured, its RC on request, TSC1 addressed to it."""
import math

import numpy as np
import pytest
from conftest import start, wait_for

from intarder_ros.can import j1939
from intarder_ros.can.config import load_config_file, load_role_config
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.models import engine_brake as eb
from intarder_ros.models import parameter_set
from intarder_ros.models.params import vector

pytestmark = pytest.mark.wallclock  # cycle times

ERC1_0F = 0x18F0000F


def _without_engine_retarder_erc1():
    data = load_config_file()
    plant = data["roles"]["plant"]
    plant["tx"] = [e for e in plant["tx"] if not (e["message"] == "ERC1" and e["sender"] == "EngineRetarder")]
    return data


def test_erc1_from_0x0f_carries_the_engine_brake_torques(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses()))
    ref = plant.engine_brake_reference_torque_Nm
    assert ref == parameter_set.load().engine_brake.reference_torque_Nm  # one reference torque
    assert plant.update_engine_brake(actual_torque_Nm=0.5 * ref, intended_torque_Nm=0.75 * ref,
                                     max_available_Nm=0.9 * ref, torque_mode=2) == 4
    codec = load_codec()
    assert wait_for(lambda: any(codec.decode_payload("ERC1", m.data)["ActualRetarderPercentTorque"] == -50
                                for m in sniffer.of(ERC1_0F)))
    v = codec.decode_payload("ERC1", sniffer.of(ERC1_0F)[-1].data)
    assert (v["ActualRetarderPercentTorque"], v["IntendedRetarderPercentTorque"],
            v["ActualMaxAvailableRetarderPercentTorque"], v["RetarderTorqueMode"]) == (-50, -75, -90, 2)
    assert plant.tx_plan()[ERC1_0F] == 0.100
    # out of range (more than 125 % of the reference) is refused and counted, the last value stays
    assert plant.update_engine_brake(actual_torque_Nm=2.0 * ref) == 0
    assert plant.stats["tx_rejected_range"] == 1


def test_no_erc1_from_0x0f_unless_configured_and_nothing_outside_the_tx_list(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses(), _without_engine_retarder_erc1()))
    assert plant.update_engine_brake(actual_torque_Nm=100.0) == 0
    ecu = start(roles, EcuSide(buses()))
    plant.update(speed_mps=10.0, ntc_ohm=2000.0)
    ecu.update(ip_A=0.5, ib=0)
    wait_for(lambda: False, timeout=1.2)
    assert ERC1_0F not in plant.tx_plan() and not sniffer.of(ERC1_0F)
    own = set(plant.addresses.values())
    sent = {i for i in sniffer.ids() if i & 0xFF in own}
    assert sent <= set(plant.tx_plan()) | {0x18EEFF00 | a for a in own}
    # the default config sends it, and again nothing else from the plant's addresses
    sniffer.clear()
    plant2 = PlantSide(buses())
    assert ERC1_0F in plant2.tx_plan()
    assert set(plant2.tx_plan()) - set(plant.tx_plan()) == {ERC1_0F}


def _tsc1(da, sa, braking_pct, mode=2, counter=0):
    codec = load_codec()
    fid = codec.frame_id("TSC1", sa=sa, da=da)
    data = codec.encode("TSC1", {"OverrideControlMode": mode, "OverrideControlModePriority": 1,
                                 "RequestedTorqueLimit": -braking_pct})
    return fid, j1939.tsc1_with_counter(data, counter, fid)


def test_tsc1_to_0x0f_moves_the_engine_brake(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    assert plant.engine_brake_request() is None
    sniffer.send(*_tsc1(0x0F, 0x27, 60.0))
    assert wait_for(lambda: plant.engine_brake_request() == 60.0)
    # not for the driveline retarder: its ECU sees no limit
    assert ecu.inputs().retarder_limit_pct is None
    # a TSC1 to the Intarder (0x10) is not an engine-brake request
    sniffer.send(*_tsc1(0x10, 0x27, 30.0, counter=1))
    assert wait_for(lambda: ecu.inputs().retarder_limit_pct == 30.0)
    assert plant.engine_brake_request() == 60.0
    # override off releases it; silence makes it stale
    sniffer.send(*_tsc1(0x0F, 0x27, 0.0, mode=0, counter=2))
    assert wait_for(lambda: plant.engine_brake_request() is None)
    sniffer.send(*_tsc1(0x0F, 0x27, 80.0, counter=3))
    assert wait_for(lambda: plant.engine_brake_request() == 80.0)
    assert wait_for(lambda: plant.engine_brake_request() is None, timeout=3.0)
    # what the request does to the model: the request as the engine brake's level
    p = vector(parameter_set.load().engine_brake)
    x, y = eb.make_state(), np.zeros(eb.N_Y)
    rpm = 2000.0
    for _ in range(3000):
        eb.step(x, p, 60.0 / 100.0, rpm * math.pi / 30.0, 8.0, 1.0, 1e-3, y)
    assert y[eb.Y_TORQUE] == pytest.approx(0.6 * eb.full_torque(p, rpm), rel=1e-3)


def test_rc_of_the_engine_retarder_on_request(buses, roles, sniffer):
    pytest.importorskip("j1939")  # can-j1939 does the transport protocol
    plant = start(roles, PlantSide(buses()))
    sniffer.clear()
    sniffer.send(*j1939.request_frame(65249, 0xF9, 0x0F))
    assert wait_for(lambda: len(sniffer.of(0x1CEBFF0F)) >= 3, timeout=2.0)
    bam = sniffer.of(0x18ECFF0F)
    assert len(bam) == 1 and j1939.requested_pgn(bam[0].data[5:8]) == 65249
    payload = b"".join(bytes(m.data[1:]) for m in sniffer.of(0x1CEBFF0F))[:19]
    rc = load_codec().decode_payload("RC", payload)
    assert rc["ReferenceRetarderTorque"] == plant.engine_brake_reference_torque_Nm == 1200.0
    assert payload == load_codec().encode("RC", load_role_config("plant").rc)
