"""The other records ``hybrid-identify`` reads (ROS-free): the control PC's record and an MCAP of the contract topics.

Both become the plant record's arrays (``t``, ``a_g``, ``force`` and the measured channels ``q`` / ``qdot``) and are
checked by :func:`hybrid_testbed.identification_record.record_from_arrays`.

**The control PC's record** (``testbed-bridge``'s ``record_file``, ``<out>/logs/testbed_bridge.record.npz``;
``hybrid_common.contract.CONTROL_RECORD_FIELDS``): the run-phase rows (``run``, ``safe_hold``), which must be
consecutive DAQ samples (``sample`` without a gap: a lost frame has no measurement).  ``t_k = (sample_k -
sample_0) / sample_rate``; ``a_g`` the tared ``ground.acceleration`` value; the measured channels the model's
sensor signals ``floor_<i>.position`` (``q``) and ``floor_<i>.velocity`` (``qdot``), a kind only when every floor
has it.  The story force over ``[t_k, t_k+1)`` is the command that answers sample ``k`` (held, ZOH, until the
next one; zero before the first): the DAQ applies a command from the sample during which it arrives (the fake
DAQ integrates ``[t_k, t_k+1)`` after the period in which the answer to frame ``k`` came), so this holds for the
commands that reached the DAQ within a period of frame ``k``.  A later one acted from a later sample: a record
with a non-zero command that left more than a period after its frame's scheduled arrival
(:func:`structure_sim.control_record.schedule_lateness`) is refused; the DAQ's own record then has the forces as
applied.

**An MCAP** (``hybrid-record``, ``hybrid-testbed --record``; topics in any namespace): ``structure/sensors``
(the measured signals, ``position[k]`` of ``name[k]``), ``structure/ground_acceleration`` (``accel.linear.x``)
and ``actuators/command`` (``effort``, stamped with the sensor sample it answers, held from that sample).  The
sensor messages are the samples: their stamps one period apart (each step within half a period of the median:
none lost), ``t_k = k h``.  The monitoring topics may be decimated (``monitor_rate``): every sensor sample needs
a ground acceleration of the same stamp, and when the commands carry a non-zero force every sample needs its
command; a record without them is refused (exit 2) rather than fitted.  A composed run publishes
``structure/sensors`` itself at ``monitor_rate`` only, then the ground acceleration (another phase of the
decimation) matches no sensor sample and the record is refused too.  A damaged or unfinished recording (no
summary: the recorder did not close it) is refused as truncated.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
from hybrid_common.model import BuildingModel
from structure_sim.control_record import schedule_lateness

from hybrid_common import contract

from .mcap_reader import read_messages
from .message_definitions import RecordingError
from .testbed_summary import CONTROL_RECORD_NAMES, RUN_MODES, held_forces, stamp_key

#: the fields that mark a ``.npz`` as the control PC's record (the plant record has ``t`` instead)
CONTROL_MARKERS = ("sample", "values", "value_names")
GROUND_SIGNAL = "ground.acceleration"


class SourceError(ValueError):
    """A control record or MCAP that cannot be identified from; the message names the file and the field."""


def measured_columns(names: list[str], model: BuildingModel, where: str) -> dict[str, list[int]]:
    """Channel (``q``, ``qdot``) -> the column of each floor's ``floor_<i>.position|velocity`` in ``names``, for
    the kinds every floor has (at least one)."""
    out: dict[str, list[int]] = {}
    for channel, suffix in (("q", "position"), ("qdot", "velocity")):
        want = [f"floor_{i}.{suffix}" for i in range(1, model.n_floors + 1)]
        if all(w in names for w in want):
            out[channel] = [names.index(w) for w in want]
    if not out:
        raise SourceError(f"{where}: no measured channel: needs floor_<i>.position or floor_<i>.velocity of every "
                          f"floor 1..{model.n_floors} of model {model.name}, has {names}")
    return out


def is_control_record(fields: list[str]) -> bool:
    """Whether the ``.npz`` fields are those of a control PC's record (not a plant record)."""
    return "t" not in fields and any(f in fields for f in CONTROL_MARKERS)


def control_record_arrays(data: dict[str, np.ndarray], model: BuildingModel, where: str) -> dict[str, np.ndarray]:
    """The plant-record arrays of a control PC's record's run phase (module docstring)."""
    for f in (*contract.CONTROL_RECORD_FIELDS, *CONTROL_RECORD_NAMES):
        if f not in data:
            raise SourceError(f"{where}: missing field {f!r} of the control PC's record (it has "
                              f"{list(contract.CONTROL_RECORD_FIELDS) + list(CONTROL_RECORD_NAMES)})")
    rate = float(np.asarray(data["sample_rate"], float))
    if not (np.isfinite(rate) and rate > 0):
        raise SourceError(f"{where}: field 'sample_rate' must be > 0 Hz, got {rate}")
    mode = np.asarray(data["mode"])
    run = np.isin(mode, RUN_MODES)
    n = int(run.sum())
    names = [str(v) for v in np.asarray(data["value_names"])]
    values = np.asarray(data["values"], float)
    if values.ndim != 2 or values.shape != (mode.size, len(names)):
        raise SourceError(f"{where}: field 'values' must have shape ({mode.size}, {len(names)}), got {values.shape}")
    force = np.asarray(data["force"], float)
    if force.ndim != 2 or force.shape[0] != mode.size:
        raise SourceError(f"{where}: field 'force' must have {mode.size} rows, got shape {force.shape}")
    sample = np.asarray(data["sample"], np.int64)[run]
    if n and np.any(np.diff(sample) != 1):
        gaps = np.flatnonzero(np.diff(sample) != 1)
        raise SourceError(f"{where}: field 'sample': the run phase is not consecutive DAQ samples ({gaps.size} "
                          f"gaps, the first after sample {int(sample[gaps[0]])}): lost frames have no measurement")
    if GROUND_SIGNAL not in names:
        raise SourceError(f"{where}: field 'value_names' has no {GROUND_SIGNAL!r} channel")
    cols = measured_columns(names, model, f"{where}: field 'value_names'")
    vals = values[run]
    sent = force[run]
    if n:
        nominal, _late = schedule_lateness(np.asarray(data["stamp"], float)[run],
                                           np.asarray(data["t_arrival"], float)[run], 1.0 / rate)
        answered = np.isfinite(sent).all(axis=1)
        late = answered & (np.abs(np.nan_to_num(sent)).max(axis=1) > 0) & (
            np.asarray(data["t_sent"], float)[run] - nominal > 1.0 / rate)
        if late.any():
            raise SourceError(f"{where}: field 't_sent': {int(late.sum())} non-zero commands left more than a "
                              "period after their frame's scheduled arrival; the DAQ applied them later than the "
                              "sample they answer (identify from the DAQ's own record instead)")
    out = {"t": (sample - (sample[0] if n else 0)) / rate, "a_g": vals[:, names.index(GROUND_SIGNAL)],
           "force": held_forces(sent)}
    out.update({c: vals[:, idx] for c, idx in cols.items()})
    return out


def _suffix_topic(topics: set[str], name: str) -> str | None:
    """The recorded topic that is the contract topic ``name`` in some namespace."""
    hits = sorted(t for t in topics if t.strip("/") == name or t.endswith("/" + name))
    return hits[0] if hits else None


def _stamp(msg: object) -> float:
    st = msg.header.stamp  # type: ignore[attr-defined]
    return float(st.sec) + 1e-9 * float(st.nanosec)


def _once_per_sample(sensors: list) -> list:
    """The sensor messages without the exact copies that follow one (same stamp, same values): a lock-step plant
    publishes sample 0 again until its answer arrives (the start handshake), and a recording holds every copy.  A
    message with the same stamp but other values stays (and fails the period check: it is not a copy)."""
    out: list = []
    for m in sensors:
        if out and _stamp(m) == _stamp(out[-1]) and list(m.position) == list(out[-1].position):
            continue
        out.append(m)
    return out


def mcap_arrays(path: str | Path, model: BuildingModel) -> dict[str, np.ndarray]:
    """The plant-record arrays of an MCAP of the contract topics (module docstring)."""
    where = f"record {str(path)!r}"
    try:
        res = read_messages(path)
    except RecordingError as exc:
        raise SourceError(f"{where}: {exc}") from None
    if res.error or not res.complete:
        raise SourceError(f"{where}: the recording is {'damaged' if res.error else 'unfinished'} (truncated: "
                          f"{res.error or 'no summary section, the recorder did not close it'})")
    topics = {m.topic for m in res.messages}
    found = {name: _suffix_topic(topics, name)
             for name in (contract.SENSORS, contract.GROUND_ACCELERATION, contract.COMMAND)}
    for name in (contract.SENSORS, contract.GROUND_ACCELERATION):
        if found[name] is None:
            raise SourceError(f"{where}: no topic {name!r} in the recording (it has {sorted(topics)})")
    sensors = _once_per_sample([m.decoded for m in res.topic(str(found[contract.SENSORS])) if m.decoded is not None])
    if len(sensors) < 2:
        raise SourceError(f"{where}: topic {contract.SENSORS!r}: {len(sensors)} messages")
    names = list(sensors[0].name)
    cols = measured_columns(names, model, f"{where}: topic {contract.SENSORS!r} names")
    t_s = np.array([_stamp(m) for m in sensors])
    steps = np.diff(t_s)
    h = float(np.median(steps))
    if not h > 0 or np.any(np.abs(steps - h) > 0.5 * h):
        bad = int(np.sum(np.abs(steps - h) > 0.5 * h)) if h > 0 else steps.size
        raise SourceError(f"{where}: topic {contract.SENSORS!r}: the stamps are not one sample period apart ({bad} "
                          f"of {steps.size} steps off the median {h:g} s by more than half of it: messages lost or "
                          "out of order)")
    y = np.full((t_s.size, len(names)), np.nan)
    for k, m in enumerate(sensors):
        if list(m.name) != names or len(m.position) != len(names):
            raise SourceError(f"{where}: topic {contract.SENSORS!r}: message {k} has other names or values than "
                              f"the first ({names})")
        y[k] = m.position
    index = {stamp_key(v): k for k, v in enumerate(t_s)}
    a_g = np.full(t_s.size, np.nan)
    for m in res.topic(str(found[contract.GROUND_ACCELERATION])):
        row = index.get(stamp_key(_stamp(m.decoded)))
        if row is not None:
            a_g[row] = float(m.decoded.accel.linear.x)
    if np.isnan(a_g).any():
        raise SourceError(f"{where}: topic {contract.GROUND_ACCELERATION!r}: {int(np.isnan(a_g).sum())} of "
                          f"{a_g.size} sensor samples have no ground acceleration of their stamp: the topic is "
                          "decimated (monitor_rate) or lost messages; identification needs it at the full rate "
                          "(record with --monitor-rate 0)")
    n_act = len(model.actuators)
    sent = np.full((t_s.size, n_act), np.nan)
    order = [a.name for a in model.actuators]
    for m in res.topic(str(found[contract.COMMAND])) if found[contract.COMMAND] else []:
        row = index.get(stamp_key(_stamp(m.decoded)))
        if row is None or not np.isnan(sent[row]).all():  # the controller's own clock (stale), or a later answer
            continue
        by_name = dict(zip(m.decoded.name, m.decoded.effort))
        if sorted(by_name) == sorted(order) and len(m.decoded.effort) == n_act:
            sent[row] = [by_name[a] for a in order]
    nonzero = bool(np.any(np.abs(np.nan_to_num(sent)) > 0))
    if nonzero and np.isnan(sent).any():
        raise SourceError(f"{where}: topic {contract.COMMAND!r}: {int(np.isnan(sent).any(axis=1).sum())} of "
                          f"{t_s.size} sensor samples have no command answering them while others carry force: "
                          "the topic is decimated or lost messages; the forces are needed at the full rate")
    return {"t": np.arange(t_s.size) * h, "a_g": a_g,
            "force": held_forces(sent) if n_act else np.zeros((t_s.size, 0)),
            **{c: y[:, idx] for c, idx in cols.items()}}


def load_npz(path: Path, where: str) -> dict[str, np.ndarray]:
    """Every field of a ``.npz`` (raises :class:`SourceError` for a truncated or malformed file)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise SourceError(f"{where}: not a readable .npz record (truncated or malformed): {exc}") from None
