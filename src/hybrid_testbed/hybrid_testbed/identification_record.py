"""Reading a run's record for identification (ROS-free): the plant record ``.npz`` of ``structure_sim``.

The plant record (:class:`structure_sim.plant_record.PlantRecord`, fields
``hybrid_common.contract.PLANT_RECORD_FIELDS``) holds, one row per sample ``t_k = k dt``:

* ``t`` (s), ``a_g`` (m/s^2, first-order hold between samples), ``force`` (story forces of the model's actuators,
  N, held over ``[t_k, t_k+1)``);
* any of the measured channels ``q`` (m), ``qdot`` (m/s), ``accel_abs`` (m/s^2), each ``(K, N)``, floor 1 first.

:func:`read_record` checks every field (shape, finiteness, a uniform time axis) and raises :class:`RecordError`
naming the field; the floor forces ``f = T s`` come from the model's actuator incidence matrix.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybrid_common.actuation import incidence_matrix
from hybrid_common.model import BuildingModel

#: measured channels a record may hold -> the signal suffix of their columns (``floor_<i>.<suffix>``)
CHANNELS: dict[str, str] = {"q": "position", "qdot": "velocity", "accel_abs": "absolute_acceleration"}
REQUIRED_FIELDS = ("t", "a_g", "force")
#: fewest samples a record must hold to be identified from
MIN_SAMPLES = 50


class RecordError(ValueError):
    """A record that cannot be identified from; the message names the file and the field."""


@dataclass(frozen=True)
class IdentificationRecord:
    """A record ready for identification.

    ``dt`` sample period (s); ``a_g`` ``(K,)`` ground acceleration (m/s^2); ``floor_forces`` ``(K, N)`` (N, on all
    floors); ``outputs`` channel name (``q``, ``qdot``, ``accel_abs``) -> ``(K, N)`` measurements; ``source`` the
    file it came from.
    """

    dt: float
    a_g: np.ndarray
    floor_forces: np.ndarray
    outputs: dict[str, np.ndarray]
    source: str = ""

    @property
    def n_samples(self) -> int:
        return int(self.a_g.size)

    def channel_names(self) -> list[str]:
        """Names of the measured columns, in the order :meth:`stacked_outputs` gives them."""
        n = self.floor_forces.shape[1]
        return [f"floor_{i}.{CHANNELS[c]}" for c in self.outputs for i in range(1, n + 1)]

    def stacked_outputs(self) -> np.ndarray:
        """``(K, n_channels)``: the measured channels side by side (``q``, then ``qdot``, then ``accel_abs``)."""
        return np.hstack([self.outputs[c] for c in self.outputs])

    def head(self, n: int) -> IdentificationRecord:
        """The first ``n`` samples."""
        return IdentificationRecord(self.dt, self.a_g[:n], self.floor_forces[:n],
                                    {c: y[:n] for c, y in self.outputs.items()}, self.source)

    def with_outputs(self, outputs: dict[str, np.ndarray]) -> IdentificationRecord:
        """The same inputs with other measurements (e.g. with sensor noise added, or resampled residuals)."""
        return IdentificationRecord(self.dt, self.a_g, self.floor_forces, outputs, self.source)


def _field(data: dict[str, np.ndarray], name: str, where: str) -> np.ndarray:
    if name not in data:
        raise RecordError(f"{where}: missing field {name!r} (a plant record has {list(REQUIRED_FIELDS)} and any "
                          f"of {list(CHANNELS)})")
    arr = np.asarray(data[name])
    if arr.dtype.kind not in "fiu":
        raise RecordError(f"{where}: field {name!r} must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise RecordError(f"{where}: field {name!r} contains NaN or inf")
    return arr


def record_from_arrays(data: dict[str, np.ndarray], model: BuildingModel, source: str = "record"
                       ) -> IdentificationRecord:
    """Check the plant-record arrays ``data`` against ``model`` and build the :class:`IdentificationRecord`."""
    t = _field(data, "t", source)
    if t.ndim != 1 or t.size < MIN_SAMPLES:
        raise RecordError(f"{source}: field 't' must be 1-D with at least {MIN_SAMPLES} samples, got shape {t.shape}")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise RecordError(f"{source}: field 't' must be uniformly spaced and increasing (dt = {dt:g} s, steps from "
                          f"{steps.min():g} to {steps.max():g} s)")
    n_samples, n_floors = t.size, model.n_floors
    a_g = _field(data, "a_g", source)
    if a_g.shape != (n_samples,):
        raise RecordError(f"{source}: field 'a_g' must have shape ({n_samples},) like 't', got {a_g.shape}")
    force = _field(data, "force", source)
    n_act = len(model.actuators)
    if force.ndim == 1 and n_act == 1:
        force = force[:, None]
    if force.shape != (n_samples, n_act):
        raise RecordError(f"{source}: field 'force' must have shape ({n_samples}, {n_act}) (the story forces of the "
                          f"model's {n_act} actuators), got {force.shape}")
    floor_forces = force @ incidence_matrix(model).T if n_act else np.zeros((n_samples, n_floors))
    outputs: dict[str, np.ndarray] = {}
    for name in CHANNELS:
        if name not in data:
            continue
        arr = _field(data, name, source)
        if arr.shape != (n_samples, n_floors):
            raise RecordError(f"{source}: field {name!r} must have shape ({n_samples}, {n_floors}) (one column per "
                              f"floor of model {model.name}), got {arr.shape}")
        outputs[name] = arr
    if not outputs:
        raise RecordError(f"{source}: no measured channel: the record needs at least one of {list(CHANNELS)}")
    return IdentificationRecord(dt, a_g, floor_forces, outputs, source)


def read_record(path: str | Path, model: BuildingModel) -> IdentificationRecord:
    """The plant record ``.npz`` at ``path``, checked against ``model`` (raises :class:`RecordError`)."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"record: file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RecordError(f"record {str(path)!r}: not a readable .npz plant record (truncated or malformed): "
                          f"{exc}") from None
    return record_from_arrays(data, model, source=f"record {str(path)!r}")
