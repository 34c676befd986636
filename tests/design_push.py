"""A design push as ``hybrid-design-node`` makes it, for the tests that push designs to a running controller."""

from __future__ import annotations

import numpy as np
from hybrid_common.model import load_model
from hybrid_common.plant import Controller, build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from independent import design_fingerprint
from rclpy.parameter import Parameter


def design_push_params(model_name: str, K: Controller, p: np.ndarray, design_id: str) -> list[Parameter]:
    """The parameters ``hybrid-design-node`` pushes to the controller: K (flattened, with shapes), p, design_id and
    the design fingerprint (computed independently, ``tests/independent.py``)."""
    model = load_model(model_name)
    out = []
    for k in ("Ac", "Bc", "Cc", "Dc"):
        M = np.asarray(getattr(K, k), float)
        out.append(Parameter(k, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in M.ravel()]))
        out.append(Parameter(f"{k}_shape", Parameter.Type.INTEGER_ARRAY, [int(s) for s in M.shape]))
    out += [Parameter(f"p.{n}", Parameter.Type.DOUBLE, float(v)) for n, v in model.p_to_dict(p).items()]
    out.append(Parameter("design_id", Parameter.Type.STRING, design_id))
    out.append(Parameter("design_fingerprint", Parameter.Type.STRING,
                         design_fingerprint(model.name, model.p_to_dict(p),
                                            {k: np.asarray(getattr(K, k), float) for k in ("Ac", "Bc", "Cc", "Dc")})))
    return out


def second_design(model_name: str) -> tuple[np.ndarray, Controller]:
    """Another design of the same building: 10 % of every device's range installed, gamma 40."""
    model = load_model(model_name)
    p = np.array([0.1 * d.upper for d in model.devices])
    return p, solve_step_a(standard_plant(build_plant(model), p), 40.0).controller
