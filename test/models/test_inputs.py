"""The kernels' input vectors u (issue 30): each U_* entry has a slot of its own, and they fill N_U."""
import pytest

from intarder_ros.models import blending, cooling, driver, ecu, vehicle


@pytest.mark.parametrize("model", [blending, cooling, driver, ecu, vehicle], ids=lambda m: m.__name__)
def test_each_input_has_a_slot_of_its_own(model):
    slots = sorted(v for k, v in vars(model).items() if k.startswith("U_"))
    assert slots == list(range(model.N_U))
