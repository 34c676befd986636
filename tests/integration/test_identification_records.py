"""hybrid-identify from the three records of one real bridge run (fake DAQ + testbed-bridge + controller +
hybrid-record, through ``hybrid-testbed --plant bridge --excitation white_noise --record``): the DAQ's plant record,
the control PC's record and the MCAP of the contract topics.

The fake DAQ runs an evaluation model (``building.factors``: the true building, perturbed from the nominal;
``sensors.*.noise``: the measured sensor signals are noisy, its plant record holds the noise-free truth), so the
plant record identifies the truth exactly and the bridge's record and the MCAP (the noisy sensor signals the
controller saw) must find it within their reported uncertainty, and agree with each other (the same samples).
A decimated MCAP (``--monitor-rate``) and a truncated bridge record exit 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import yaml
from hybrid_common.errors import ExitCode
from hybrid_common.model import load_model
from ros_harness import BIN, claim_domain, ros_env

# alone (not marked parallel): the runs record every contract topic with hybrid-record, and beside another test
# under a load average of 9-11 the recorder once missed the controller's first 23 messages of a lock-step run

K_FACTORS = [1.10, 0.92, 1.04, 0.88, 1.13]
EVALUATION = {"name": "ident-truth", "design_model": "lab-5story-si", "building": {"factors": {"stiffness": K_FACTORS}},
              "sensors": {"position": {"noise": 3.0e-5}, "velocity": {"noise": 3.0e-4}}}


def _testbed(tmp: Path, out: Path, *extra: str) -> None:
    with claim_domain() as domain:
        env = ros_env(tmp, domain, HYBRID_TESTBED_PLANT="bridge")
        run = subprocess.run([str(BIN / "hybrid-testbed"), "lab-5story-si", "--evaluation-model",
                              str(tmp / "evaluation.yaml"), "--excitation", "white_noise", "--band", "0.5", "20",
                              "--rms", "0.5", "--sample-rate", "200", "--design-node", "off", "--out", str(out),
                              "--quiet", *extra], env=env, capture_output=True, text=True, timeout=240)
    assert run.returncode == ExitCode.OK, run.stderr[-3000:]


def _identify(record: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "hybrid-identify"), str(record), "--model", "lab-5story-si", "--out", str(out),
                           "--bootstrap", "0", "--fit", "stiffness"], capture_output=True, text=True, timeout=120)


def _stiffness(path: Path) -> tuple[np.ndarray, np.ndarray]:
    params = load_model(path).extra["identification"]["parameters"]
    names = [f"story_{i}.stiffness" for i in range(1, 6)]
    return (np.array([params[n]["value"] for n in names]), np.array([params[n]["sigma"] for n in names]))


def test_bridge_record_and_mcap_identify_the_plant_records_building(tmp_path) -> None:
    (tmp_path / "evaluation.yaml").write_text(yaml.safe_dump(EVALUATION))
    run = tmp_path / "run"
    mcap = tmp_path / "run.mcap"
    _testbed(tmp_path, run, "--duration", "4", "--record", str(mcap))
    records = {"plant": run / "logs" / "fake_daq.record.npz", "bridge": run / "logs" / "testbed_bridge.record.npz",
               "mcap": mcap}
    k, sigma = {}, {}
    for name, path in records.items():
        res = _identify(path, tmp_path / f"{name}.yaml")
        assert res.returncode == ExitCode.OK, res.stderr
        k[name], sigma[name] = _stiffness(tmp_path / f"{name}.yaml")
    nominal = np.array(load_model("lab-5story-si").story_stiffness)
    assert np.allclose(k["plant"], nominal * K_FACTORS, rtol=1e-6)  # noise-free: the truth
    for name in ("bridge", "mcap"):
        z = (k[name] - k["plant"]) / sigma[name]
        assert np.all(np.abs(z) < 3.5), (name, z)
        assert np.all(sigma[name] / k[name] < 0.01)  # a meaningful uncertainty: the noise is seen, not huge
    assert np.allclose(k["mcap"], k["bridge"], rtol=1e-9)  # the same samples, through another file format

    truncated = tmp_path / "truncated.record.npz"
    data = records["bridge"].read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    res = _identify(truncated, tmp_path / "x.yaml")
    assert res.returncode == ExitCode.INVALID_INPUT and "truncated or malformed" in res.stderr, res.stderr

    decimated = tmp_path / "decimated.mcap"
    _testbed(tmp_path, tmp_path / "run_decimated", "--duration", "1", "--monitor-rate", "50",
             "--record", str(decimated))
    res = _identify(decimated, tmp_path / "x.yaml")
    assert res.returncode == ExitCode.INVALID_INPUT, res.stderr
    assert "ground_acceleration" in res.stderr and "decimated" in res.stderr, res.stderr
    assert not (tmp_path / "x.yaml").exists()
