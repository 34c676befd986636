"""hybrid-identify: output-error fit, subspace cross-check, record errors and the model file.

The synthetic records come from an independent simulation (tests/identification_synthetic.py: scipy ``lsim`` of the
perturbed building, not the project's simulator).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hybrid_common.errors import ExitCode
from hybrid_common.model import ModelError, load_model, model_from_dict
from hybrid_testbed.identification_model import mac, model_modes, simulate_record
from hybrid_testbed.identification_record import RecordError, read_record, record_from_arrays
from hybrid_testbed.output_error import fit_output_error
from hybrid_testbed.subspace import identify_subspace
from identification_synthetic import (
    DAMPING_FACTORS,
    MODEL,
    STIFFNESS_FACTORS,
    synthetic_record,
    true_frequencies,
    true_system,
)

EXE = Path(sys.executable).parent / "hybrid-identify"  # the console script of this environment


@pytest.fixture(scope="module")
def nominal():  # noqa: ANN201
    return load_model(MODEL)


@pytest.fixture(scope="module")
def record(nominal):  # noqa: ANN001, ANN201
    return record_from_arrays(synthetic_record(), nominal)


@pytest.fixture(scope="module")
def fit(nominal, record):  # noqa: ANN001, ANN201
    return fit_output_error(nominal, record, ("stiffness", "damping"), bootstrap=8, seed=1)


def test_fit_recovers_the_perturbed_building_within_its_reported_uncertainty(nominal, fit) -> None:  # noqa: ANN001
    truth = np.concatenate([np.array(nominal.story_stiffness) * STIFFNESS_FACTORS,
                            np.array(nominal.story_damping) * DAMPING_FACTORS])
    z = (fit.values - truth) / fit.sigma
    assert np.all(np.abs(z) < 4.0), dict(zip(fit.names, z))
    assert np.all(np.abs(fit.values[:5] / truth[:5] - 1) < 0.005)  # stiffness within 0.5 %
    assert np.all(np.abs(fit.values[5:] / truth[5:] - 1) < 0.05)  # damping within 5 %
    # the noise-resampling estimate agrees with the Jacobian's within a factor of 2.5
    ratio = fit.sigma_bootstrap / fit.sigma
    assert np.all((ratio > 0.4) & (ratio < 2.5)), dict(zip(fit.names, ratio))
    # held out: the fitted model leaves the noise (2 % of RMS -> NRMSE ~ 0.02), the nominal one much more
    assert max(fit.nrmse.values()) < 0.04
    assert max(fit.nrmse_nominal.values()) > 3 * max(fit.nrmse.values())
    assert not fit.warnings


def test_fitted_frequencies_match_the_true_eigenvalues(nominal, fit) -> None:  # noqa: ANN001
    f_true, _ = true_frequencies(true_system(nominal)[0])
    assert np.allclose(model_modes(fit.model).frequencies_hz, f_true, rtol=2e-3)


def test_subspace_frequencies_and_shapes(nominal, record, fit) -> None:  # noqa: ANN001
    f_true, zeta_true = true_frequencies(true_system(nominal)[0])
    sub = identify_subspace(record, 2 * nominal.n_floors, 15.0)
    assert sub.frequencies_hz.shape == (5,)
    assert np.allclose(sub.frequencies_hz, f_true, rtol=5e-3)
    assert np.allclose(sub.damping_ratios[:3], zeta_true[:3], rtol=0.25)
    assert np.all(np.diag(mac(sub.shapes, model_modes(fit.model).shapes)) > 0.95)


def test_modal_response_matches_the_project_simulator(nominal) -> None:  # noqa: ANN001
    from hybrid_common.actuation import incidence_matrix
    from structure_sim.simulation import simulate

    rng = np.random.default_rng(5)
    n = 400
    data = {"t": np.arange(n) * 0.004, "a_g": rng.standard_normal(n), "force": 50.0 * rng.standard_normal((n, 5)),
            "q": np.zeros((n, 5)), "qdot": np.zeros((n, 5)), "accel_abs": np.zeros((n, 5))}
    rec = record_from_arrays(data, nominal)
    out = simulate_record(nominal, rec)
    X, acc = simulate(nominal, data["a_g"], 0.004, floor_forces=data["force"] @ incidence_matrix(nominal).T)
    assert np.allclose(out["q"], X[:, :5], rtol=0, atol=1e-10 * np.abs(X).max())
    assert np.allclose(out["qdot"], X[:, 5:], rtol=0, atol=1e-10 * np.abs(X[:, 5:]).max())
    assert np.allclose(out["accel_abs"], acc, rtol=0, atol=1e-10 * np.abs(acc).max())


def test_record_without_excitation_warns_not_identifiable(nominal) -> None:  # noqa: ANN001
    rec = record_from_arrays(synthetic_record(seconds=4.0, excite=False), nominal)
    fit = fit_output_error(nominal, rec, ("stiffness", "damping"), bootstrap=0)
    text = " ".join(fit.warnings)
    assert "no excitation" in text
    assert "not identifiable" in text
    assert np.all(~np.isfinite(fit.sigma))


def test_record_field_errors_name_the_field(nominal, tmp_path) -> None:  # noqa: ANN001
    data = synthetic_record(seconds=1.0)
    bad = dict(data)
    del bad["a_g"]
    with pytest.raises(RecordError, match="'a_g'"):
        record_from_arrays(bad, nominal)
    bad = dict(data, q=data["q"][:, :3])
    with pytest.raises(RecordError, match="'q'.*shape"):
        record_from_arrays(bad, nominal)
    bad = dict(data, t=data["t"] ** 2)
    with pytest.raises(RecordError, match="'t'.*uniformly"):
        record_from_arrays(bad, nominal)
    with pytest.raises(RecordError, match="does not exist"):
        read_record(tmp_path / "none.npz", nominal)


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=120)


def test_console_script_malformed_truncated_or_incomplete_record_exits_2(tmp_path) -> None:
    good = tmp_path / "good.npz"
    np.savez(good, **synthetic_record(seconds=2.0))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a record\n" * 10)
    incomplete = tmp_path / "incomplete.npz"
    np.savez(incomplete, **{k: v for k, v in synthetic_record(seconds=2.0).items() if k != "force"})
    for path, needle in ((truncated, "truncated or malformed"), (garbage, "truncated or malformed"),
                         (incomplete, "'force'")):
        res = _run(str(path), "--model", MODEL, "--out", str(tmp_path / "x.yaml"))
        assert res.returncode == ExitCode.INVALID_INPUT, res.stderr
        assert needle in res.stderr
        assert not (tmp_path / "x.yaml").exists()
    res = _run(str(good), "--model", MODEL, "--out", str(tmp_path / "x.yaml"), "--fit", "stiffness,height")
    assert res.returncode == ExitCode.INVALID_INPUT and "--fit" in res.stderr


def test_console_script_writes_a_strict_identified_model(tmp_path) -> None:
    rec = tmp_path / "run.npz"
    np.savez(rec, **synthetic_record(seconds=8.0, fs=200.0))
    out = tmp_path / "identified.yaml"
    res = _run(str(rec), "--model", MODEL, "--out", str(out), "--bootstrap", "2", "--json")
    assert res.returncode == ExitCode.OK, res.stderr
    summary = json.loads(res.stdout)
    model = load_model(out)
    assert model.name == f"{MODEL}-identified"
    block = model.extra["identification"]
    assert block["fitted"] == ["stiffness", "damping"]
    assert summary["parameters"]["story_1.stiffness"]["value"] == pytest.approx(model.story_stiffness[0])
    nominal = load_model(MODEL)
    assert np.allclose(np.array(model.story_stiffness) / nominal.story_stiffness, STIFFNESS_FACTORS, rtol=0.01)
    assert len(block["modes"]["subspace_frequencies_hz"]) == 5
    # the block survives a round trip through the model dictionary
    assert model_from_dict(model.to_dict()).extra["identification"] == block


def test_model_schema_checks_the_identification_block() -> None:
    data = yaml.safe_load((Path(__file__).resolve().parents[2] / "src/hybrid_common/hybrid_common/data/models"
                           / f"{MODEL}.yaml").read_text())
    k1 = float(data["floors"][0]["story_stiffness"])  # YAML 1.1 reads 2.2e5 as a string
    ok = {"method": "output error", "parameters": {"story_1.stiffness": {"value": k1, "sigma": 1.0}}}
    assert model_from_dict({**data, "identification": ok}).extra["identification"] == ok
    with pytest.raises(ModelError, match="identification.recrod: unknown key; did you mean record"):
        model_from_dict({**data, "identification": {**ok, "recrod": "x"}})
    with pytest.raises(ModelError, match="story_1.stiffness.value.*differs"):
        model_from_dict({**data, "identification": {"parameters": {"story_1.stiffness": {"value": 2 * k1}}}})
    with pytest.raises(ModelError, match="story_9.damping: not a parameter"):
        model_from_dict({**data, "identification": {"parameters": {"story_9.damping": {"value": 1.0}}}})
    with pytest.raises(ModelError, match="sigma: must be a number >= 0"):
        model_from_dict({**data, "identification": {"parameters": {"story_1.stiffness": {"value": k1,
                                                                                        "sigma": -1}}}})


def test_masses_from_ground_excitation_alone_are_flagged_and_kept_near_nominal(nominal, record) -> None:  # noqa: ANN001
    fit = fit_output_error(nominal, record, ("stiffness", "damping", "mass"), bootstrap=0)
    text = " ".join(fit.warnings)
    assert "only their ratios are identifiable" in text and "ill-conditioned" in text
    masses = fit.values[10:]
    assert np.all(np.abs(masses / np.array(nominal.masses) - 1) < 0.1)  # the common scale held near nominal
    # the ratios stiffness / mass are what the record determines: those match the truth
    k_over_m = fit.values[:5] / masses.mean()
    truth = np.array(nominal.story_stiffness) * STIFFNESS_FACTORS / np.mean(nominal.masses)
    assert np.allclose(k_over_m, truth, rtol=0.01)
