"""The evaluation-model schema: strict keys (place and nearest valid key), ranges, the building it resolves to."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hybrid_common.evaluation_model import (
    builtin_evaluation_model_names,
    evaluation_model_from_dict,
    load_evaluation_model,
    resolve_building,
)
from hybrid_common.model import ModelError, load_model


@pytest.mark.parametrize("data, message", [
    ({"name": "x", "sensor": {}}, "sensor: unknown key; did you mean sensors?"),
    ({"sensors": {"position": {"nosie": 1e-3}}}, "sensors.position.nosie: unknown key; did you mean noise?"),
    ({"sensors": {"positon": {}}}, "sensors.positon: unknown key; did you mean position?"),
    ({"actuators": {"tua": 0.01}}, "actuators.tua: unknown key; did you mean tau?"),
    ({"building": {"factors": {"stifness": 0.9}}}, "building.factors.stifness: unknown key; did you mean stiffness?"),
    ({"building": {"random": {"cov": {"damping": 0.2}, "sed": 1}}},
     "building.random.sed: unknown key; did you mean seed?"),
    ({"table": {"omega": 10.0}}, "table.omega: unknown key; did you mean omega_n?"),
    ({"actuators": {"tau": 0.01, "omega_n": 100.0, "zeta": 0.5}}, "actuators: give either tau"),
    ({"actuators": {"omega_n": 100.0}}, "actuators: a second-order model needs both omega_n"),
    ({"actuators": {"rate_limit": 0}}, "actuators.rate_limit: must be > 0"),
    ({"sensors": {"position": {"bits": 12}}}, "sensors.position.bits: quantisation needs the full scale"),
    ({"sensors": {"position": {"bits": 40, "range": 1.0}}}, "sensors.position.bits: must be an integer in [1, 32]"),
    ({"sensors": {"velocity": {"noise_percent": 1.0}}}, "sensors.velocity.noise_percent: a noise in % of range"),
    ({"sensors": {"velocity": {"noise": 1.0, "noise_percent": 1.0, "range": 1}}}, "give noise (absolute RMS) or"),
    ({"sensors": {"position": {"dropout": 1.0}}}, "sensors.position.dropout: must be a probability in [0, 1)"),
    ({"sensors": {"position": {"dropout_value": "zero"}}}, "sensors.position.dropout_value: must be one of"),
    ({"delay": -0.001}, "delay: must be >= 0"),
    ({"delay": {"seconds": 0.001}}, "delay: expected the transport delay"),
    ({"building": {"factors": {"stiffness": [0.9, -1.0]}}}, "building.factors.stiffness[1]: must be > 0"),
    ({"building": {"random": {"seed": 3}}}, "building.random.cov: a random draw needs"),
])
def test_strict_schema_errors_name_the_place(data, message):
    with pytest.raises(ModelError) as err:
        evaluation_model_from_dict(data)
    assert message in str(err.value)


def test_building_errors_against_the_design_model():
    lab = load_model("lab-5story-si")
    with pytest.raises(ModelError, match=r"building.factors.mass: expected one number or 5 \(one per floor\)"):
        resolve_building(evaluation_model_from_dict({"building": {"factors": {"mass": [1.0, 1.1]}}}), lab)
    with pytest.raises(ModelError, match="building.model: its sensors"):
        resolve_building(evaluation_model_from_dict({"building": {"model": "ten-story-si"}}), lab)
    with pytest.raises(ModelError, match="design_model: evaluation model 'lab-5story-si-table' describes"):
        resolve_building(load_evaluation_model("lab-5story-si-table"), load_model("lu-skelton-5story"))
    with pytest.raises(ModelError, match="neither a file nor a built-in evaluation model"):
        load_evaluation_model("no-such-table")


def test_factors_and_random_draw_resolve_and_are_reported():
    lab = load_model("lab-5story-si")
    ev = evaluation_model_from_dict({"name": "r", "building": {
        "factors": {"stiffness": [0.9, 1.0, 1.0, 1.0, 1.1], "damping": 2.0},
        "random": {"cov": {"stiffness": 0.1, "mass": 0.05}, "seed": 11}}})
    b1, r1 = resolve_building(ev, lab)
    b2, r2 = resolve_building(ev, lab)
    assert r1 == r2 and r1["seed"] == 11 and b1.story_stiffness == b2.story_stiffness
    np.testing.assert_allclose(np.array(b1.story_stiffness) / np.array(lab.story_stiffness),
                               r1["factors"]["stiffness"], rtol=1e-12)
    np.testing.assert_allclose(r1["factors"]["damping"], 2.0)  # no cov on damping: only the factor
    assert b1.sensors == lab.sensors and b1.devices == lab.devices and b1.actuators == lab.actuators
    _, r3 = resolve_building(ev, lab, seed=12)
    assert r3["seed"] == 12 and r3["factors"]["stiffness"] != r1["factors"]["stiffness"]
    # the draw: log-normal, mean 1 and coefficient of variation cov (over many seeds)
    plain = evaluation_model_from_dict({"building": {"random": {"cov": {"stiffness": 0.1}}}})
    f = np.concatenate([resolve_building(plain, lab, seed=s)[1]["factors"]["stiffness"] for s in range(600)])
    assert abs(f.mean() - 1.0) < 0.01 and abs(f.std() / f.mean() - 0.1) < 0.01
    sigma = math.sqrt(math.log1p(0.01))
    assert abs(np.log(f).std() - sigma) < 0.01


def test_builtin_lab_table_model():
    assert "lab-5story-si-table" in builtin_evaluation_model_names()
    ev = load_evaluation_model("lab-5story-si-table")
    assert ev.design_model == "lab-5story-si"
    assert ev.actuators.order == 1 and 0 < ev.delay < 0.002 and ev.table.order == 2
    assert ev.sensor("position").step == pytest.approx(0.2 / 2**16)
    building, report = resolve_building(ev, load_model("lab-5story-si"))
    assert report["evaluation_model"] == "lab-5story-si-table" and report["seed"] is None
    assert all(0.7 <= f <= 0.95 for f in report["factors"]["stiffness"])
