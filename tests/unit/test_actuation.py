"""Tests of hybrid_common.actuation against hand-computed incidence, tendon and brace cases."""

from __future__ import annotations

import numpy as np
import pytest
from hybrid_common.actuation import ActuationError, ActuatorMap, incidence_matrix
from hybrid_common.model import load_model, model_from_dict


def model(actuators, control_floors=(1, 2, 3)):
    return model_from_dict({
        "name": "a3", "units": "SI",
        "floors": [{"mass": 1.0, "story_stiffness": 1.0}] * 3,
        "sensors": {"signals": ["floor_1.position"]},
        "control": {"floors": list(control_floors)},
        "performance": [{"kind": "drift", "story": 1}],
        "actuators": actuators,
    })


def test_incidence_matrix_by_hand():
    m = model([{"story": 1}, {"story": 2}, {"story": 3}])
    np.testing.assert_array_equal(incidence_matrix(m), [[1, -1, 0], [0, 1, -1], [0, 0, 1]])


def test_exact_solution_all_floors():
    am = ActuatorMap(model([{"story": 1}, {"story": 2}, {"story": 3}]))
    u = np.array([1.0, 2.0, 3.0])
    s = am.story_forces(u)
    # story 3 carries the roof force, story 2 the top two floors, story 1 all floors (shear accumulation)
    np.testing.assert_allclose(s, [6.0, 5.0, 3.0])
    np.testing.assert_allclose(am.floor_forces(s), u)
    assert am.exact_all_floors


def test_unreachable_floor_forces_raise():
    with pytest.raises(ActuationError, match="control floors"):
        ActuatorMap(model([{"story": 1}, {"story": 2}]))  # floor 3 cannot be pushed
    with pytest.raises(ActuationError, match="no actuators"):
        ActuatorMap(model([]))


def test_partial_control_floors_with_reaction():
    # only floor 3 controlled, one actuator on story 3: +s on floor 3, reaction -s on floor 2
    am = ActuatorMap(model([{"story": 3}], control_floors=(3,)))
    assert not am.exact_all_floors
    s = am.story_forces([2.0])
    np.testing.assert_allclose(s, [2.0])
    np.testing.assert_allclose(am.floor_forces(s), [0.0, -2.0, 2.0])
    # with actuators on stories 1..3 the same request is produced with zero force elsewhere
    am3 = ActuatorMap(model([{"story": 1}, {"story": 2}, {"story": 3}], control_floors=(3,)))
    np.testing.assert_allclose(am3.floor_forces(am3.story_forces([2.0])), [0.0, 0.0, 2.0], atol=1e-12)


def test_brace_saturation():
    am = ActuatorMap(model([{"story": 1, "force_limit": 5.0}, {"story": 2, "force_limit": 5.0},
                            {"story": 3, "force_limit": 5.0}]))
    cmd = am.saturate([7.0, -9.0, 1.0])
    np.testing.assert_allclose(cmd.achieved, [5.0, -5.0, 1.0])
    np.testing.assert_array_equal(cmd.saturated, [True, True, False])
    assert np.all(np.isnan(cmd.tensions))


def test_tendon_pair():
    m = load_model("lab-5story-si")  # tendons at 30 deg, T0 = 1000 N, limit 2000 N
    am = ActuatorMap(m)
    c = np.cos(np.radians(30.0))
    cmd = am.saturate([500.0, -500.0, 2000.0, 0.0, -5000.0])
    # unsaturated: T_a = 1000 + 500/(2c), T_b = 1000 - 500/(2c); achieved = requested
    np.testing.assert_allclose(cmd.tensions[0], [1000 + 250 / c, 1000 - 250 / c])
    np.testing.assert_allclose(cmd.achieved[:2], [500.0, -500.0])
    # 2000 N horizontal: 2000/(2c) = 1154.7 > T0 -> T_b slack (0), T_a = 2000 (limit) -> s = 2000 c
    np.testing.assert_allclose(cmd.tensions[2], [2000.0, 0.0])
    np.testing.assert_allclose(cmd.achieved[2], 2000.0 * c)
    np.testing.assert_allclose(cmd.tensions[3], [1000.0, 1000.0])
    np.testing.assert_allclose(cmd.achieved[4], -2000.0 * c)
    np.testing.assert_array_equal(cmd.saturated, [False, False, True, False, True])
    assert (cmd.tensions >= 0).all() and (cmd.tensions <= 2000).all()
    np.testing.assert_allclose(am.max_story_force, 2000.0 * c)
    assert am.tendon_names[:2] == ["story_1.tendon_a", "story_1.tendon_b"]


def test_tendon_one_slack_below_limit():
    m = model([{"story": s, "type": "tendon", "angle_deg": 0.0, "force_limit": 10.0, "pretension": 2.0}
               for s in (1, 2, 3)])
    am = ActuatorMap(m)
    cmd = am.saturate([6.0, 0.0, 0.0])  # T_a = 5, T_b = -1 -> 0: achieved 5 (not 6)
    np.testing.assert_allclose(cmd.tensions[0], [5.0, 0.0])
    np.testing.assert_allclose(cmd.achieved[0], 5.0)


def test_clip_physical_idempotent_and_bad_input():
    am = ActuatorMap(load_model("lab-5story-si"))
    s, clipped = am.clip_physical([3000.0, 0, 0, 0, 0])
    s2, clipped2 = am.clip_physical(s)
    np.testing.assert_array_equal(s, s2)
    assert clipped[0] and not clipped2.any()
    with pytest.raises(ActuationError, match="expected 5"):
        am.story_forces([1.0, 2.0])
    with pytest.raises(ActuationError, match="NaN"):
        am.saturate([np.nan, 0, 0, 0, 0])
