"""Design files: what ``hybrid-design`` writes and what every node loads.

A design file is YAML holding the summary (see :func:`summary_dict`) plus the model it was computed for
(``model_data``, so a design file is self-contained) and the iteration history.  Matrices are nested lists.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .constants import DEFAULT_MODEL
from .model import BuildingModel, ModelError, load_model, model_from_dict
from .plant import Controller


@dataclass(frozen=True)
class Design:
    """A loaded design: the model, passive parameters ``p`` (device order) and the controller ``K``."""

    model: BuildingModel
    p: np.ndarray
    controller: Controller
    inputs: list[str]  # measured signal names, order of y (controller inputs)
    outputs: list[str]  # actuated signal names, order of u (controller outputs)
    gamma1: float
    design_id: str
    data: dict[str, Any]


def controller_to_dict(K: Controller, inputs: list[str], outputs: list[str]) -> dict[str, Any]:
    return {
        "Ac": K.Ac.tolist(), "Bc": K.Bc.tolist(), "Cc": K.Cc.tolist(), "Dc": K.Dc.tolist(),
        "inputs": list(inputs), "outputs": list(outputs),
    }


def _matrix(data: dict[str, Any], key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    try:
        M = np.array(data[key], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise ModelError(f"controller.{key}: missing or not a numeric matrix") from None
    if M.size == 0:
        M = M.reshape(tuple(0 if s is None else s for s in shape))
    if M.ndim != 2:
        raise ModelError(f"controller.{key}: expected a 2-D matrix, got {M.ndim} dimensions")
    for axis, s in enumerate(shape):
        if s is not None and M.shape[axis] != s:
            raise ModelError(f"controller.{key}: expected shape {shape}, got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ModelError(f"controller.{key}: contains NaN or inf")
    return M


def controller_from_dict(data: dict[str, Any]) -> tuple[Controller, list[str], list[str]]:
    """Parse and shape-check ``{Ac, Bc, Cc, Dc, inputs, outputs}``."""
    inputs, outputs = list(data.get("inputs", [])), list(data.get("outputs", []))
    ny, nu = len(inputs), len(outputs)
    Dc = _matrix(data, "Dc", (nu, ny))
    Cc = _matrix(data, "Cc", (nu, None))
    nc = Cc.shape[1]
    Ac = _matrix(data, "Ac", (nc, nc))
    Bc = _matrix(data, "Bc", (nc, ny))
    return Controller(Ac, Bc, Cc, Dc), inputs, outputs


def save_design(path: str | Path, summary: dict[str, Any], model: BuildingModel,
                history: list[dict[str, Any]] | None = None) -> None:
    """Write the design file (summary + ``model_data`` + ``history``)."""
    doc = dict(summary)
    doc["model_data"] = model.to_dict()
    doc["history"] = history or []
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120))


def load_design(path: str | Path) -> Design:
    """Load a design file written by :func:`save_design`; :class:`ModelError` for a binary (not UTF-8) or
    unparseable file."""
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError as exc:
        raise ModelError(f"design file {path} is not a text file ({exc.reason} at byte {exc.start})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ModelError(f"design file {path}: cannot parse: {exc}") from None
    if not isinstance(data, dict):
        raise ModelError(f"design file {path}: expected a mapping")
    model = model_from_dict(data["model_data"]) if "model_data" in data else load_model(data["model"])
    p = model.p_from_dict(data.get("p", {}))
    K, inputs, outputs = controller_from_dict(data.get("controller", {}))
    if inputs != model.sensor_names:
        raise ModelError(f"controller.inputs {inputs} differ from the model's sensors {model.sensor_names}")
    if outputs != model.input_names:
        raise ModelError(f"controller.outputs {outputs} differ from the model's inputs {model.input_names}")
    gamma1 = float(data.get("gamma1", float("nan")))
    design_id = str(data.get("design_id", Path(path).stem))
    return Design(model, p, K, inputs, outputs, gamma1, design_id, data)


def resolve_model(model_name: str = "", design_file: str = "") -> tuple[BuildingModel, np.ndarray, str, str | None]:
    """The model (and ``p``) a node runs with: from ``design_file`` when given (its model wins), else the model
    ``model_name`` (default ``lu-skelton-5story``) with ``p = 0``.

    Returns ``(model, p, source, warning)``; ``warning`` says when ``model_name`` was overridden by the file.
    """
    if design_file:
        design = load_design(design_file)
        warning = None
        if model_name and model_name != design.model.name:
            warning = f"model {model_name!r} ignored: the design file holds model {design.model.name!r}"
        return design.model, design.p, f"design {design.design_id}", warning
    model = load_model(model_name or DEFAULT_MODEL)
    return model, model.p_from_dict({}), "parameters", None
