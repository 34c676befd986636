"""The identification loop through the real programs: ``hybrid-testbed --excitation`` on a building the test
perturbs from the nominal (the sim runs the perturbed model), then ``hybrid-identify`` of the plant record with the
NOMINAL model finds the perturbed values (the plant record is noise-free: the fit is exact up to round-off)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import yaml
from hybrid_common.errors import ExitCode
from hybrid_common.model import load_model
from ros_harness import BIN, claim_domain, ros_env

# may run beside another test (pytest.ini, marker parallel): a lock-step launcher run, exact identification
pytestmark = pytest.mark.parallel

K_FACTORS = np.array([1.10, 0.92, 1.04, 0.88, 1.13])
D_FACTORS = np.array([1.4, 0.7, 1.2, 0.8, 1.0])


def test_excitation_run_then_identify_finds_the_perturbed_building(tmp_path) -> None:
    nominal = load_model("lab-5story-si")
    data = nominal.to_dict()
    data["name"] = "lab-5story-si-truth"
    for fl, kf, df in zip(data["floors"], K_FACTORS, D_FACTORS):
        fl["story_stiffness"] *= float(kf)
        fl["story_damping"] *= float(df)
    truth = tmp_path / "truth.yaml"
    truth.write_text(yaml.safe_dump(data, sort_keys=False))
    run_dir = tmp_path / "run"
    with claim_domain() as domain:
        env = ros_env(tmp_path, domain, HYBRID_TESTBED_PLANT="sim")
        run = subprocess.run([str(BIN / "hybrid-testbed"), "lab-5story-si", "--model", str(truth), "--excitation",
                              "white_noise", "--band", "0.5", "20", "--rms", "0.5", "--duration", "6",
                              "--sample-rate", "200", "--design-node", "off", "--out", str(run_dir), "--quiet"],
                             env=env, capture_output=True, text=True, timeout=240)
    assert run.returncode == ExitCode.OK, run.stderr[-3000:]
    record = run_dir / "logs" / "structure_sim.record.npz"
    assert record.is_file()
    out = tmp_path / "identified.yaml"
    ident = subprocess.run([str(BIN / "hybrid-identify"), str(record), "--model", "lab-5story-si", "--out", str(out),
                            "--bootstrap", "0"], capture_output=True, text=True, timeout=120)
    assert ident.returncode == ExitCode.OK, ident.stderr
    model = load_model(out)
    assert np.allclose(np.array(model.story_stiffness) / nominal.story_stiffness, K_FACTORS, rtol=1e-4)
    assert np.allclose(np.array(model.story_damping) / nominal.story_damping, D_FACTORS, rtol=1e-3)
    assert model.extra["identification"]["record"] == str(record)
