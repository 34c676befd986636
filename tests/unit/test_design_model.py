"""Model files: validation errors name the field and range; plant matrices vs hand-built ones."""

import copy

import numpy as np
import pytest
from hybrid_common.model import ModelError, builtin_model_names, load_model, model_from_dict
from hybrid_common.plant import build_plant, standard_plant


def _base() -> dict:
    return load_model("lu-skelton-5story").to_dict()


def test_builtin_models_load_and_round_trip():
    assert {"lu-skelton-5story", "lab-5story-si"} <= set(builtin_model_names())
    for name in builtin_model_names():
        m = load_model(name)
        assert model_from_dict(m.to_dict()) == m


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda d: d["floors"][2].update(mass=-1.0), "floors[3].mass"),
        (lambda d: d["floors"][0].update(story_stiffness=0.0), "floors[1].story_stiffness"),
        (lambda d: d["devices"][0].update(lower=0.6, upper=0.5), "lower bound 0.6 is above upper bound 0.5"),
        (lambda d: d["devices"][0].update(story=7), "devices[0].story: must be an integer in [1, 5]"),
        (lambda d: d["sensors"]["signals"].append("floor_9.position"), "floor 9"),
        (lambda d: d["sensors"]["signals"].append("floor_2.acceleration"), "not one of"),
        (lambda d: d.update(units="imperial"), "units: must be one of"),
        (lambda d: d["control"].update(floors=[1, 1]), "control.floors"),
        (lambda d: d["performance"][0].update(kind="velocity"), "performance[0].kind"),
    ],
)
def test_bad_model_input_names_the_field(mutate, needle):
    d = copy.deepcopy(_base())
    mutate(d)
    with pytest.raises(ModelError, match=None) as exc:
        model_from_dict(d)
    assert needle in str(exc.value)


def test_unknown_model_name_lists_builtins():
    with pytest.raises(ModelError, match="lu-skelton-5story"):
        load_model("no-such-building")


def test_p_box_errors_name_the_device():
    m = load_model("lu-skelton-5story")
    with pytest.raises(ModelError, match=r"story_1.damping.*\[0.0, 0.12726\]"):
        m.p_from_dict({"story_1.damping": 0.2})
    with pytest.raises(ModelError, match="unknown device"):
        m.p_from_dict({"story_9.damping": 0.1})


def test_shear_building_matrices_against_hand_built_two_story():
    d = {
        "name": "two", "units": "SI",
        "floors": [{"mass": 2.0, "story_stiffness": 30.0, "story_damping": 0.3},
                   {"mass": 1.0, "story_stiffness": 20.0, "story_damping": 0.2}],
        "devices": [{"kind": "stiffness", "story": 2, "lower": 0, "upper": 10},
                    {"kind": "damping", "story": 1, "lower": 0, "upper": 1},
                    {"kind": "mass", "floor": 2, "lower": 0, "upper": 1}],
        "sensors": {"signals": ["floor_1.position", "floor_2.velocity"]},
        "control": {"floors": [2]},
        "performance": [{"kind": "drift", "story": 2}, {"kind": "acceleration", "floor": 1}],
    }
    m = model_from_dict(d)
    pl = build_plant(m)
    p = np.array([5.0, 0.5, 0.25])
    M = np.diag([2.0, 1.25])
    K = np.array([[30 + 25.0, -25.0], [-25.0, 25.0]])
    D = np.array([[0.3 + 0.5 + 0.2, -0.2], [-0.2, 0.2]])
    A_expected = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, K), -np.linalg.solve(M, D)]])
    sp = standard_plant(pl, p)
    np.testing.assert_allclose(sp.A, A_expected, atol=1e-12)
    np.testing.assert_allclose(sp.Bu[:, 0], [0, 0, 0, 1 / 1.25])
    np.testing.assert_allclose(sp.Cy, [[1, 0, 0, 0], [0, 0, 0, 1]])
    # drift row: q2 - q1; acceleration row = qddot_1 = row 3 of A, feed-through 1 (docs/method.md reading)
    np.testing.assert_allclose(sp.hinf.Cz[0], [-1, 1, 0, 0])
    np.testing.assert_allclose(sp.hinf.Cz[1], A_expected[2])
    np.testing.assert_allclose(sp.hinf.Dzw[:, 0], [0, 1])
    assert pl.case == "A5"


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["floors"][1].update(stifness=1.0),
         "floors[2].stifness: unknown key; did you mean story_stiffness?"),
        (lambda d: d.update(devise=[]), "devise: unknown key; did you mean devices?"),
        (lambda d: d["devices"][3].update(uper=0.4), "devices[3].uper: unknown key; did you mean upper?"),
        (lambda d: d["devices"][0].update(floor=2), "devices[0].floor: unknown key for a stiffness device; "
                                                     "did you mean story?"),
        (lambda d: d["sensors"].update(nosie=0.1), "sensors.nosie: unknown key; did you mean noise?"),
        (lambda d: d["control"].update(wieght=2.0), "control.wieght: unknown key; did you mean weight?"),
        (lambda d: d["performance"][4].update(flor=3), "performance[4].flor: unknown key; did you mean floor?"),
        (lambda d: d["performance"][0].update(reading="absolute"), "performance[0].reading: unknown key for a drift"),
        (lambda d: d["actuators"][2].update(force_limt=5.0), "actuators[2].force_limt: unknown key; "
                                                              "did you mean force_limit?"),
        (lambda d: d.update(ground_filter={"type": "kanai_tajimi", "omega_g": 1.0, "zeta_g": 0.3, "intensty": 1.0}),
         "ground_filter.intensty: unknown key; did you mean intensity?"),
    ],
)
def test_unknown_key_is_an_error_naming_key_place_and_nearest(mutate, message):
    d = copy.deepcopy(_base())
    mutate(d)
    with pytest.raises(ModelError) as exc:
        model_from_dict(d)
    assert message in str(exc.value)


def test_story_heights_is_a_known_top_level_key():
    d = copy.deepcopy(_base())
    d["story_heights"] = 3.5
    assert model_from_dict(d).extra["story_heights"] == 3.5


def test_box_error_prints_plain_numbers():
    m = load_model("lu-skelton-5story")
    with pytest.raises(ModelError) as exc:
        m.p_from_dict({"story_1.damping": np.float64(5.0)})
    assert "= 5.0 is outside its box [0.0, 0.12726]" in str(exc.value) and "np.float64" not in str(exc.value)
