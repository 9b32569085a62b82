"""A model kernel's input vector u by name, for tests: the kernels take u with their U_* indices
(models/*.py, issue 30), and a test reads better naming the few entries it sets."""
import numpy as np


def inputs(model, **values) -> np.ndarray:
    """`model`'s (a models/ module) input vector with the named entries (its U_<NAME> constants,
    lower case: inputs(vehicle, gear_req=6, grade_rad=0.02)), the others 0."""
    u = np.zeros(model.N_U)
    for name, value in values.items():
        u[getattr(model, f"U_{name.upper()}")] = value
    return u
