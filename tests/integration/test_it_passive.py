"""``passive: installed`` against ``passive: emulated`` through ``hybrid-testbed`` (what a lab runs).

A passive-only design (``K = 0``; added stiffness on stories 1 and 3, added damping on story 1, the lab model
measures every floor's displacement and the velocities of floors 1, 3 and 5) is run twice on lab-5story-si, El
Centro at 0.15 g, 3 s at 200 Hz, lock-step: once with the devices installed in the simulated building, once on
the bare building with the actuators emulating them from the measured signals.  Checked by hand, from the
records (no project numerics):

* installed: no actuator force; the report lists the devices the operator installs;
* emulated: the applied story force is exactly ``-k_i d_i - c_i v_i`` of the run's own displacements and
  velocities at each sample (the sensors are noise-free), on story 1's and story 3's actuators only;
* the emulated passive forces equal the installed ones (computed from the installed run's response) within the
  sampling error: the emulated force is held over each 5 ms period, the installed device acts continuously.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from ros_harness import run_node

# may run beside another test (pytest.ini, marker parallel): lock-step launcher runs, forces checked sample by sample
pytestmark = pytest.mark.parallel

MODEL = "lab-5story-si"
RATE, DURATION, PGA_G = 200.0, 3.0, 0.15
P = {"story_1.stiffness": 50000.0, "story_3.stiffness": 50000.0, "story_1.damping": 1500.0}


@pytest.fixture
def passive_design(tmp_path: Path) -> Path:
    model = load_model(MODEL)
    p = model.p_from_dict(P)
    n_y, n_u = len(model.sensor_names), len(model.input_names)
    K = Controller(-np.eye(1), np.zeros((1, n_y)), np.zeros((n_u, 1)), np.zeros((n_u, n_y)))  # no active force
    summary = {"model": MODEL, "mode": "passive", "gamma1": 1000.0, "design_id": "passive-emulation-test",
               "p": model.p_to_dict(p), "controller": controller_to_dict(K, model.sensor_names, model.input_names)}
    path = tmp_path / "passive_design.yaml"
    save_design(path, summary, model)
    return path


def _run(tmp_path: Path, ros_env: dict[str, str], design: Path, passive: str) -> tuple[dict, dict]:
    out = tmp_path / passive
    r = run_node("hybrid-testbed", ros_env, args=[MODEL, "--design", str(design), "--duration", str(DURATION),
                                                  "--sample-rate", str(RATE), "--pga-g", str(PGA_G), "--passive",
                                                  passive, "--json", "--out", str(out)], timeout=200)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), dict(np.load(out / "hybrid_run.npz"))


def _story(q: np.ndarray) -> np.ndarray:
    """Story drift (or drift rate) from floor values relative to the ground."""
    return np.diff(np.hstack([np.zeros((q.shape[0], 1)), q]), axis=1)


def _passive_forces(q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """-k d - c v per story (N), by hand from P."""
    d, v = _story(q), _story(qdot)
    f = np.zeros_like(d)
    f[:, 0] = -P["story_1.stiffness"] * d[:, 0] - P["story_1.damping"] * v[:, 0]
    f[:, 2] = -P["story_3.stiffness"] * d[:, 2]
    return f


@pytest.mark.timeout(400)
def test_emulated_passive_forces_equal_the_installed_ones(tmp_path, ros_env, passive_design, plant):
    inst_summary, inst = _run(tmp_path, ros_env, passive_design, "installed")
    emu_summary, emu = _run(tmp_path, ros_env, passive_design, "emulated")
    n = int(DURATION * RATE) + 1
    for s in (inst_summary, emu_summary):
        assert s["run"]["complete"] and s["run"]["recorded_samples"] == n, s["run"]
        assert s["armed_at_sample"] == 0, s
    assert inst_summary["passive"] == {"mode": "installed", "devices": P}
    assert emu_summary["passive"]["mode"] == "emulated" and emu_summary["passive"]["devices"] == P
    emulation = emu_summary["passive"]["emulation"]
    assert emulation["stories"] == ["story_1", "story_3"] and emulation["samples_limited"] == 0, emulation

    assert np.all(inst["story_forces"] == 0.0)  # installed: K = 0, nothing from the actuators
    # emulated: the applied force is -k d - c v of the run's own (noise-free) measurements, sample by sample
    f_emu = emu["story_forces"]
    expected = _passive_forces(emu["q"], emu["qdot"])
    peak = np.abs(expected).max()
    assert peak > 50.0  # a real force (N), well below the tendons' 1.73 kN
    np.testing.assert_allclose(f_emu, expected, rtol=0, atol=1e-9 * peak)
    # against the installed devices: the same forces within the sampling error (held over 5 ms, ~2 % of the peak)
    f_inst = _passive_forces(inst["q"], inst["qdot"])
    err = np.abs(f_emu - f_inst).max()
    assert err < 0.05 * np.abs(f_inst).max(), (err, np.abs(f_inst).max())
    drift_err = np.abs(_story(emu["q"]) - _story(inst["q"])).max()
    assert drift_err < 0.05 * np.abs(_story(inst["q"])).max(), drift_err
