"""hybrid-identify's other records on synthetic arrays: the control PC's record (``testbed-bridge``) and an MCAP of
the contract topics, mapped onto the plant record's ``t``, ``a_g``, floor forces and measured channels; records
of the wrong kind, with a gap, a late command, a decimated topic or truncated: exit 2 naming the field."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.actuation import incidence_matrix
from hybrid_common.contract import CONTROL_MODES
from hybrid_common.errors import ExitCode
from hybrid_common.model import load_model
from hybrid_testbed.identification_record import RecordError, read_record
from hybrid_testbed.mcap_writer import McapRecorder
from identification_synthetic import MODEL, synthetic_record

EXE = Path(sys.executable).parent / "hybrid-identify"
RATE = 250.0  # synthetic_record's default fs
FIRST_SAMPLE = 700  # the DAQ's sample index of the first run-phase row


@pytest.fixture(scope="module")
def nominal():  # noqa: ANN201
    return load_model(MODEL)


@pytest.fixture(scope="module")
def plant(nominal):  # noqa: ANN001, ANN201
    """Plant-record arrays with story forces that change every sample (zero in the synthetic record)."""
    data = synthetic_record(seconds=2.0)
    rng = np.random.default_rng(5)
    data["force"] = rng.normal(0, 100.0, (data["t"].size, len(nominal.actuators)))
    return data


def control_arrays(plant: dict, nominal, drop_answer: int = 40) -> dict:  # noqa: ANN001
    """The control PC's record of ``plant``: a check row first, then one run row per sample whose answer (the story
    force acting over ``[t_k, t_k+1)``) left 1 ms after the frame; row ``drop_answer`` unanswered (NaN)."""
    n, nf = plant["t"].size, nominal.n_floors
    names = ([f"floor_{i}.position" for i in range(1, nf + 1)] + [f"floor_{i}.velocity" for i in (1, 3)]
             + ["ground.acceleration"])
    values = np.hstack([plant["q"], plant["qdot"][:, [0, 2]], plant["a_g"][:, None]])
    sample = np.arange(FIRST_SAMPLE - 1, FIRST_SAMPLE + n)
    stamp = sample / RATE
    force = np.vstack([np.zeros((1, plant["force"].shape[1])), plant["force"]])
    t_sent = stamp + 0.05 + 1e-3
    force[1 + drop_answer], t_sent[1 + drop_answer] = np.nan, np.nan
    mode = np.r_[CONTROL_MODES.index("check"), np.full(n, CONTROL_MODES.index("armed"))]
    return {"sample": sample, "seq": sample, "stamp": stamp, "t_arrival": stamp + 0.05,
            "raw": np.vstack([np.zeros((1, len(names))), values]), "values": np.vstack([np.ones((1, len(names))),
                                                                                       values]),
            "force": force, "t_sent": t_sent, "answers": np.where(np.isfinite(t_sent), sample, -1), "mode": mode,
            "command": force.copy(), "value_names": np.array(names),
            "actuator_names": np.array([a.name for a in nominal.actuators]),
            "tare_names": np.array(names), "tare": np.zeros(len(names)), "sample_rate": np.array(RATE),
            "mode_names": np.array(CONTROL_MODES)}


def test_control_record_maps_onto_the_plant_record(nominal, plant, tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "testbed_bridge.record.npz"
    np.savez(path, **control_arrays(plant, nominal, drop_answer=40))
    rec = read_record(path, nominal)
    assert "control PC" in rec.source
    assert rec.dt == pytest.approx(1 / RATE)
    assert rec.n_samples == plant["t"].size  # the check row is not part of it
    assert list(rec.outputs) == ["q"]  # velocities of floors 1 and 3 only: not a full channel
    assert np.array_equal(rec.outputs["q"], plant["q"])
    assert np.array_equal(rec.a_g, plant["a_g"])
    # the answer to sample k acts over [t_k, t_k+1); the unanswered sample 40 keeps the force of sample 39
    story = plant["force"].copy()
    story[40] = story[39]
    assert np.allclose(rec.floor_forces, story @ incidence_matrix(nominal).T)


def test_control_record_with_a_gap_a_late_command_or_a_missing_field_is_refused(nominal, plant, tmp_path) -> None:  # noqa: ANN001
    good = control_arrays(plant, nominal)
    cases = {"gap": ({k: (np.delete(v, 100, axis=0) if k in ("sample", "seq", "stamp", "t_arrival", "raw", "values",
                                                                "force", "t_sent", "answers", "mode", "command") else v)
                      for k, v in good.items()}, "'sample'.*not consecutive"),
             "late": (dict(good, t_sent=np.where(np.arange(good["mode"].size) == 60, good["stamp"] + 0.2,
                                                 good["t_sent"])), "'t_sent'.*1 non-zero commands"),
             "missing": ({k: v for k, v in good.items() if k != "mode"}, "missing field 'mode'")}
    for name, (arrays, needle) in cases.items():
        path = tmp_path / f"{name}.npz"
        np.savez(path, **arrays)
        with pytest.raises(RecordError, match=needle):
            read_record(path, nominal)


def _header(k: int) -> dict:
    ns = round(k * 1e9 / RATE)
    return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": "ground"}


def write_mcap(path: Path, plant: dict, nominal, ground_every: int = 1, close: bool = True) -> None:  # noqa: ANN001
    """The contract topics of ``plant`` in namespace ``/lab1``: sensors (positions of every floor), the ground
    acceleration of every ``ground_every``-th sample and each sample's command (its stamp)."""
    names = [f"floor_{i}.position" for i in range(1, nominal.n_floors + 1)]
    actuators = [a.name for a in nominal.actuators]
    rec = McapRecorder(path)
    for k in range(plant["t"].size):
        rec.write("/lab1/structure/sensors", "sensor_msgs/msg/JointState",
                  {"header": _header(k), "name": names, "position": plant["q"][k].tolist(), "velocity": [],
                   "effort": []}, log_time_ns=k + 1)
        if k % ground_every == 0:
            rec.write("/lab1/structure/ground_acceleration", "geometry_msgs/msg/AccelStamped",
                      {"header": _header(k), "accel": {"linear": {"x": float(plant["a_g"][k]), "y": 0.0, "z": 0.0},
                                                       "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}},
                      log_time_ns=k + 1)
        rec.write("/lab1/actuators/command", "sensor_msgs/msg/JointState",
                  {"header": _header(k), "name": actuators[::-1], "position": [], "velocity": [],
                   "effort": plant["force"][k][::-1].tolist()}, log_time_ns=k + 1)
    if close:
        rec.close()
    else:
        rec.flush()


def test_mcap_maps_onto_the_plant_record(nominal, plant, tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "run.mcap"
    write_mcap(path, plant, nominal)
    rec = read_record(path, nominal)
    assert rec.dt == pytest.approx(1 / RATE, rel=1e-6)
    assert np.allclose(rec.outputs["q"], plant["q"], rtol=0, atol=0)
    assert np.array_equal(rec.a_g, plant["a_g"])
    assert np.allclose(rec.floor_forces, plant["force"] @ incidence_matrix(nominal).T)


def test_decimated_unfinished_or_wrong_kind_records_exit_2(nominal, plant, tmp_path) -> None:  # noqa: ANN001
    decimated = tmp_path / "decimated.mcap"
    write_mcap(decimated, plant, nominal, ground_every=5)
    unfinished = tmp_path / "unfinished.mcap"
    write_mcap(unfinished, plant, nominal, close=False)
    wrong = tmp_path / "summary.npz"
    np.savez(wrong, samples=np.arange(10), watchdog=np.zeros(3))
    for path, needle in ((decimated, "ground_acceleration'.*decimated"), (unfinished, "unfinished"),
                         (wrong, "missing field 't'.*control PC's record")):
        res = subprocess.run([str(EXE), str(path), "--model", MODEL, "--out", str(tmp_path / "x.yaml")],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == ExitCode.INVALID_INPUT, res.stderr
        assert re.search(needle, res.stderr), res.stderr
        assert not (tmp_path / "x.yaml").exists()
