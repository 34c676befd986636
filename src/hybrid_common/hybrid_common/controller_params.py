"""The ROS-parameter format of a controller ``K``: one home for the design tool, the controller and the testbed.

Each matrix ``Ac``, ``Bc``, ``Cc``, ``Dc`` of :class:`hybrid_common.plant.Controller` is a double-array parameter
holding its values row-major, beside an integer-array parameter ``<name>_shape`` = ``[rows, cols]``
(e.g. ``Ac`` = ``[a11, a12, a21, a22]``, ``Ac_shape`` = ``[2, 2]``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .plant import Controller

#: The controller matrices, in the order of :class:`~hybrid_common.plant.Controller`.
MATRICES = ("Ac", "Bc", "Cc", "Dc")
#: The shape parameter of each matrix (``Ac_shape`` ...).
SHAPES = tuple(f"{k}_shape" for k in MATRICES)
#: Every ROS parameter that carries ``K`` (matrices and shapes).
CONTROLLER_PARAMS = (*MATRICES, *SHAPES)


def shape_param(matrix: str) -> str:
    """Name of the shape parameter of ``matrix`` (``'Ac'`` -> ``'Ac_shape'``)."""
    return f"{matrix}_shape"


def controller_from_flat(flat: Mapping[str, Sequence[float]], shapes: Mapping[str, Sequence[int]]) -> Controller:
    """Controller from flattened (row-major) matrices ``{'Ac': [...], ...}`` and shapes ``{'Ac': [r, c], ...}``.

    Raises ``ValueError`` naming the matrix when a shape is not two non-negative integers or does not match
    the number of values.  Finiteness and consistency with the model are checked by the controller's validation
    (:func:`active_controller.validation.validate_controller`).
    """
    mats = {}
    for key in MATRICES:
        shape = [int(s) for s in shapes.get(key, [])]
        if len(shape) != 2 or min(shape) < 0:
            raise ValueError(f"{shape_param(key)}: expected two non-negative integers [rows, cols], got {shape}")
        values = np.asarray(list(flat.get(key, [])), dtype=float)
        if values.size != shape[0] * shape[1]:
            raise ValueError(f"{key}: {values.size} values do not fill shape {shape} ({shape[0] * shape[1]} needed)")
        mats[key] = values.reshape(shape)
    return Controller(mats["Ac"], mats["Bc"], mats["Cc"], mats["Dc"])


def _matrix(K: Controller | Mapping[str, Any], key: str) -> np.ndarray:
    """Matrix ``key`` of ``K`` (a Controller or a mapping of nested lists); not 2-D (an empty list) -> 0 x 0."""
    M = np.array(K[key] if isinstance(K, Mapping) else getattr(K, key), dtype=float)
    return M if M.ndim == 2 else M.reshape(0, 0)


def controller_to_flat(K: Controller | Mapping[str, Any]) -> tuple[dict[str, list[float]], dict[str, list[int]]]:
    """Inverse of :func:`controller_from_flat`: row-major values and ``[rows, cols]`` shapes of each matrix.

    ``K`` is a :class:`~hybrid_common.plant.Controller` or a mapping ``{'Ac': nested lists, ...}`` (a design
    file's ``controller``); a matrix that is not 2-D there (an empty list) is taken as 0 x 0.
    """
    mats = {k: _matrix(K, k) for k in MATRICES}
    flat = {k: [float(v) for v in M.ravel()] for k, M in mats.items()}
    shapes = {k: [int(s) for s in M.shape] for k, M in mats.items()}
    return flat, shapes


def controller_to_params(K: Controller | Mapping[str, Any]) -> dict[str, list]:
    """The ROS parameters of ``K``: ``{'Ac': row-major values, 'Ac_shape': [rows, cols], 'Bc': ...}``."""
    flat, shapes = controller_to_flat(K)
    params: dict[str, list] = {}
    for key in MATRICES:
        params[key] = flat[key]
        params[shape_param(key)] = shapes[key]
    return params


def design_fingerprint(model_name: str, p: Mapping[str, float], K: Controller | Mapping[str, Any]) -> str:
    """16 hex digits of SHA-256 over the model's name, the passive parameters ``p`` (device name -> value, model
    units) and ``K`` (row-major values and shapes): what a pushed controller is checked against -- a ``K`` made
    for another model or another ``p`` has another fingerprint (the controller's ``design_fingerprint``)."""
    flat, shapes = controller_to_flat(K)
    key = json.dumps({"model": str(model_name), "p": {str(k): float(v) for k, v in p.items()},
                      "K": flat, "shapes": shapes}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:16]
