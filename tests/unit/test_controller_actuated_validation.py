"""A new K is refused when the sampled closed loop with the controller node's actuator model and transport delay is
unstable, naming the margin it misses (issue 16 item 3).  The reference is the brute force of
tests/test_design_margins.py: the plant sampled by scipy's cont2discrete on T/8, the controller by cont2discrete at
T, the commands applied after the delay at the fine step, a first-order actuator integrated in the fine-step plant,
stability read off the growth of the response."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from active_controller.core import ControlCore
from active_controller.validation import PlantContext, actuator_and_delay, validate_controller
from hybrid_common.evaluation_model import ActuatorSpec, load_evaluation_model
from test_design_margins import SUB, T, grows, velocity_feedback

TAU = 0.02  # s: a 8 Hz first-order actuator
DELAY = 0.02  # s: 10 samples at 500 Hz, more than the loop stands with that actuator
GAIN = 3.0  # a K of three times the gains stands less delay


def test_a_k_is_refused_for_a_delay_it_cannot_take() -> None:
    model, p, K = velocity_feedback()
    assert validate_controller(K, PlantContext(model, p), T).ok
    v = validate_controller(K, PlantContext(model, p, ActuatorSpec(tau=TAU), DELAY), T)
    assert not v.ok and v.info["misses"] == "delay_s", v.reason
    assert "delay margin (delay_s)" in v.reason and "20 ms transport delay" in v.reason, v.reason
    stands = v.info["largest_stable_delay_s"]
    assert 2 * T < stands < DELAY
    # the brute force agrees on both sides of the delay the loop stands (delays on its fine grid)
    h = T / SUB
    below, above = math.floor(0.93 * stands / h) * h, math.ceil(1.07 * stands / h) * h
    assert not grows(model, p, K, delay=below, tau=TAU)
    assert grows(model, p, K, delay=above, tau=TAU)
    assert grows(model, p, K, delay=DELAY, tau=TAU)
    assert validate_controller(K, PlantContext(model, p, ActuatorSpec(tau=TAU), below), T).ok


def test_an_actuator_too_slow_for_k_names_the_bandwidth_margin() -> None:
    model, p, K = velocity_feedback()
    slow = ActuatorSpec(tau=0.3)  # 0.53 Hz: unstable even without delay
    v = validate_controller(K, PlantContext(model, p, slow, 1e-3), T)
    assert not v.ok and v.info["misses"] == "actuator_bandwidth_hz", v.reason
    assert "actuator bandwidth margin (actuator_bandwidth_hz)" in v.reason
    assert grows(model, p, K, tau=slow.tau, n_samples=20000)  # the slow actuator's loop grows slowly: 40 s


def test_the_running_controller_is_kept_when_a_new_k_is_refused() -> None:
    model, p, K = velocity_feedback()
    ctx = PlantContext(model, p, ActuatorSpec(tau=TAU), 0.01)  # K stands 12 ms with these actuators
    core = ControlCore(ctx, K, T, design_id="kept")
    stronger = dataclasses.replace(K, Cc=GAIN * K.Cc, Dc=GAIN * K.Dc)
    v = core.propose(stronger, design_id="too strong")
    assert not v.ok and v.info["misses"] == "delay_s", v.reason
    assert core.design_id == "kept" and core.counts["rejected_K"] == 1


def test_actuator_and_delay_parameters() -> None:
    lab = load_evaluation_model("lab-5story-si-table")
    assert actuator_and_delay(evaluation_model="lab-5story-si-table") == (lab.actuators, lab.delay)
    assert actuator_and_delay(0.005, 0.0, 0.0, 0.001) == (ActuatorSpec(tau=0.005), 0.001)
    assert actuator_and_delay(0.0, 2 * np.pi * 30, 0.7)[0].order == 2
    for kwargs, field in (({"tau": 0.005, "evaluation_model": "lab-5story-si-table"}, "evaluation_model"),
                          ({"evaluation_model": "no-such-table"}, "evaluation_model"),
                          ({"tau": 0.005, "omega_n": 100.0, "zeta": 0.7}, "actuator_tau"),
                          ({"omega_n": 100.0}, "actuator_zeta"),
                          ({"delay": -1.0}, "transport_delay")):
        with pytest.raises(ValueError, match=field):
            actuator_and_delay(**kwargs)
