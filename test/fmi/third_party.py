"""A supplier-style FMU, built here with pythonfmu's own builder (not ours): a first-order lag of a heat
flow, with names of its own (`Q_in`, `Q_lagged`, `tau`; pythonfmu 0.7 declares no units, the
descriptions say kW... and W is what it gets), and a parameter that makes it fail (raise) from a given
time on, as a supplier's model that diverges would. And its mapping onto the graph's topics."""
from __future__ import annotations

import math
from pathlib import Path

import yaml

SLAVE = '''
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class SupplierLag(Fmi2Slave):
    author = "a supplier"
    description = "first-order lag of a heat flow: dQ_lagged/dt = (Q_in - Q_lagged) / tau, exact over each step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau = 2.0
        self.fail_after = 1e9
        self.Q_in = 0.0
        self.Q_lagged = 0.0
        self.register_variable(Real("tau", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    description="time constant [s]"))
        self.register_variable(Real("fail_after", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, description="diverges from this time [s]"))
        self.register_variable(Real("Q_in", causality=Fmi2Causality.input, description="heat flow in [W]"))
        self.register_variable(Real("Q_lagged", causality=Fmi2Causality.output, description="lagged heat flow [W]"))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_after:
            raise RuntimeError("the supplier model diverged")
        self.Q_lagged += (self.Q_in - self.Q_lagged) * (1.0 - math.exp(-step_size / self.tau))
        return True
'''


def lag_fmu(folder: Path) -> Path:
    """The lag FMU (folder/lag.fmu), built by pythonfmu's FmuBuilder."""
    from pythonfmu import FmuBuilder

    folder.mkdir(parents=True, exist_ok=True)
    script = folder / "lag.py"
    script.write_text(SLAVE)
    return Path(FmuBuilder.build_FMU(script, dest=folder / "lag.fmu"))


def lag_mapping(path: Path, fmu: Path, tau_s: float = 0.5, fail_after_s: float = 1e9) -> Path:
    """A mapping: the vehicle's engine power in, the lagged power out on /supplier/lag_state, at 10 Hz."""
    doc = {"fmu": str(fmu), "step_s": 0.1,
           "inputs": {"/vehicle/state": {"type": "named_vector", "stamp": "this_step",
                                         "fields": {"engine_power_W": "Q_in"}}},
           "outputs": {"/supplier/lag_state": {"type": "named_vector", "fields": {"lagged_power_W": "Q_lagged"}}},
           "parameters": {"tau": tau_s, "fail_after": fail_after_s}}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def lag_response(inputs: list, tau_s: float, dt_s: float = 0.1) -> list:
    """What the lag gives for `inputs` (one a step), from 0: the reference the node's outputs must equal."""
    y, out = 0.0, []
    a = 1.0 - math.exp(-dt_s / tau_s)
    for u in inputs:
        y += (u - y) * a
        out.append(y)
    return out
