"""Recording an offline simulation as the contract topics (ROS-free): :func:`write_simulation` writes a
:class:`hybrid_testbed.eval_simulation.SimResult` to MCAP with :class:`hybrid_testbed.mcap_writer.McapRecorder`.

The rest of recording lives beside it: the writer (:mod:`hybrid_testbed.mcap_writer`), the reader
(:mod:`hybrid_testbed.mcap_reader`), message definitions (:mod:`hybrid_testbed.message_definitions`) and the CSV
export (:mod:`hybrid_testbed.mcap_csv`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hybrid_common import contract

from .mcap_writer import McapRecorder

#: The five evaluation topics in the default namespace (absolute name -> ROS 2 type), as
#: :func:`write_simulation` writes them.
CONTRACT_TOPICS: dict[str, str] = {
    contract.resolve("", t): contract.TOPIC_TYPES[t]
    for t in (contract.SENSORS, contract.RESPONSE, contract.GROUND_ACCELERATION, contract.COMMAND,
              contract.FLOOR_FORCES)
}


def _stamp(t: float) -> dict[str, int]:
    sec, nanosec = contract.stamp_parts(t)
    return {"sec": sec, "nanosec": nanosec}


def _joint_state(t: float, names: list[str], position: Any = (), velocity: Any = (), effort: Any = ()) -> dict:
    return {"header": {"stamp": _stamp(t), "frame_id": "ground"}, "name": names,
            "position": [float(v) for v in position], "velocity": [float(v) for v in velocity],
            "effort": [float(v) for v in effort]}


def _abs(name: str) -> str:
    """A contract topic in the default namespace (``structure/sensors`` -> ``/structure/sensors``)."""
    return contract.resolve("", name)


def write_simulation(path: str | Path, model: Any, result: Any, t0_ns: int = 0) -> Path:
    """Write a :class:`hybrid_testbed.eval_simulation.SimResult` as the contract topics (stamps = simulation time;
    log time = ``t0_ns`` + simulation time).  Sensors are the noise-free measured signals."""
    N = model.n_floors
    floors = [f"floor_{i}" for i in range(1, N + 1)]
    acts = [a.name for a in model.actuators]
    sens_idx = [(s.floor - 1) + (N if s.quantity == "velocity" else 0) for s in model.sensors]
    recorder = McapRecorder(path, flush_every=1000, metadata={"model": model.name, "units": model.units})
    try:
        for k, t in enumerate(result.t):
            lt = t0_ns + round(t * 1e9)
            x = np.concatenate([result.q[k], result.qdot[k]])
            recorder.write(_abs(contract.SENSORS), contract.TOPIC_TYPES[contract.SENSORS],
                      _joint_state(t, model.sensor_names, x[sens_idx]), lt, lt)
            recorder.write(_abs(contract.RESPONSE), contract.TOPIC_TYPES[contract.RESPONSE],
                      _joint_state(t, floors, result.q[k], result.qdot[k], result.abs_acc[k]), lt, lt)
            recorder.write(_abs(contract.GROUND_ACCELERATION), contract.TOPIC_TYPES[contract.GROUND_ACCELERATION],
                      {"header": {"stamp": _stamp(t), "frame_id": "ground"},
                       "accel": {"linear": {"x": float(result.ag[k]), "y": 0.0, "z": 0.0},
                                 "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}}, lt, lt)
            if acts and result.s.size:
                recorder.write(_abs(contract.COMMAND), contract.TOPIC_TYPES[contract.COMMAND],
                          _joint_state(t, acts, effort=result.s[k]), lt, lt)
            if result.u.size:
                recorder.write(_abs(contract.FLOOR_FORCES), contract.TOPIC_TYPES[contract.FLOOR_FORCES],
                          _joint_state(t, model.input_names, effort=result.u[k]), lt, lt)
    finally:
        recorder.close()
    return Path(path)
