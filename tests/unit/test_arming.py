"""ROS-free cores of the managed lifecycle: the arming gate and its disarm ramp (hybrid_common.arming), and the
passive devices emulated by the actuators (active_controller.passive_emulation).  Expected values by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from active_controller.passive_emulation import PassiveEmulator
from hybrid_common.arming import ARMED, DISARMING, SHADOW, ArmGate, ramp_samples
from hybrid_common.model import load_model


def test_gate_shadow_arm_and_linear_ramp_sample_by_sample():
    gate = ArmGate(ramp_samples(0.5, 10.0))  # 5 samples
    assert gate.ramp_n == 5 and gate.mode == SHADOW
    assert [gate.step() for _ in range(3)] == [0.0, 0.0, 0.0]  # samples 0..2 in shadow
    gate.arm()
    assert [gate.step() for _ in range(2)] == [1.0, 1.0] and gate.mode == ARMED  # samples 3, 4
    gate.disarm()
    assert gate.mode == DISARMING
    factors = [gate.step() for _ in range(7)]  # samples 5..11
    np.testing.assert_allclose(factors, [0.8, 0.6, 0.4, 0.2, 0.0, 0.0, 0.0], rtol=0, atol=1e-15)
    assert gate.mode == SHADOW
    assert gate.events.armed_at_sample == 3 and gate.events.disarmed_at_sample == 5
    gate.arm()  # re-armed: the first events stay
    assert gate.step() == 1.0 and gate.events.armed_at_sample == 3


def test_gate_zero_ramp_and_disarm_in_shadow():
    gate = ArmGate(0)
    gate.disarm()  # nothing to ramp
    assert gate.step() == 0.0 and gate.events.disarmed_at_sample is None
    gate.arm()
    gate.step()
    gate.disarm()
    assert gate.step() == 0.0 and gate.mode == SHADOW and gate.events.disarmed_at_sample == 2
    with pytest.raises(ValueError, match="ramp_n"):
        ArmGate(-1)
    with pytest.raises(ValueError, match="disarm_ramp_s"):
        ramp_samples(-0.1, 100.0)


def test_emulated_story_forces_by_hand():
    model = load_model("lab-5story-si")  # positions of every floor, velocities of floors 1, 3, 5
    p = model.p_from_dict({"story_1.stiffness": 1000.0, "story_1.damping": 50.0, "story_4.stiffness": 2000.0})
    emu = PassiveEmulator(model, p)
    y = np.array([0.01, 0.03, 0.02, 0.05, 0.04, 0.1, 0.2, 0.3])  # q1..q5, v1, v3, v5
    s = emu.story_forces(y)
    expected = np.zeros(5)
    expected[0] = -1000.0 * 0.01 - 50.0 * 0.1  # story 1: drift to the ground
    expected[3] = -2000.0 * (0.05 - 0.02)  # story 4: q4 - q3, no damping (no floor-4 velocity needed)
    np.testing.assert_allclose(s, expected, rtol=1e-15)
    assert emu.summary()["stories"] == ["story_1", "story_4"] and emu.summary()["limit"] is None

    limited = PassiveEmulator(model, p, limit=20.0)
    np.testing.assert_allclose(limited.story_forces(y), [-15.0, 0.0, 0.0, -20.0, 0.0], rtol=1e-15)
    assert limited.samples_limited == 1 and math.isclose(limited.peak, 60.0)


def test_emulation_refusals_name_the_reason():
    model = load_model("lab-5story-si")
    with pytest.raises(ValueError, match=r"story_2 needs the measured signals \['floor_2.velocity'"):
        PassiveEmulator(model, model.p_from_dict({"story_2.damping": 10.0}))
    with pytest.raises(ValueError, match="passive_force_limit"):
        PassiveEmulator(model, np.zeros(len(model.devices)), limit=0.0)
