"""ROS-free tests of the pieces of the composed control host (no node processes):

* ``ControlCore.on_sample(..., defer_advance=True)`` + ``complete()`` gives the commands of the plain call, and both
  equal the design discretised by ``scipy.signal.cont2discrete`` (ZOH) and stepped by hand, with the lab tendons'
  story forces written out (nothing saturates);
* ``contract.monitor_due``: the staggered monitoring phases, checked by enumeration;
* ``fake_daq.timing_summary`` against percentiles interpolated by hand;
* ``control_host.link`` refuses nodes not built with ``composed=True`` (stand-in objects);
* ``TestbedConfig.effective_composition`` and the lock-step/composition conflict.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from active_controller.core import ControlCore
from active_controller.plausibility import derive_limits, story_force_capacity
from active_controller.validation import PlantContext
from hybrid_common.actuation import ActuatorMap
from hybrid_common.constants import G_STD
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from hybrid_design.synthesis import solve_step_a
from hybrid_testbed.cli import build_parser
from hybrid_testbed.testbed_config import ConfigError, apply_overrides, load_config
from independent import tendon_story_forces, zoh_controller_outputs
from structure_sim.fake_daq import timing_summary

from hybrid_common import contract
from hybrid_testbed import control_host

RATE = 500.0
T = 1.0 / RATE
N_SAMPLES = 50


@pytest.fixture(scope="module")
def lab() -> tuple[PlantContext, Controller]:
    ctx = PlantContext(load_model("lab-5story-si"), np.zeros(10))
    return ctx, solve_step_a(ctx.sp, 50.0).controller


def _core(ctx: PlantContext, K: Controller) -> ControlCore:
    """The core as the node builds it: actuator map, saturation fed back, plausibility limits."""
    model = ctx.model
    amap = ActuatorMap(model)
    inv = 1.0 / story_force_capacity(model, ctx.p, amap.max_story_force)
    return ControlCore(ctx, K, T, stale_timeout=1.0, actuator_map=amap.command,
                       limits=derive_limits(model, ctx.p, 2 * G_STD),
                       feedback=lambda c: (amap.Tc @ c.achieved, float(np.max(np.abs(c.requested) * inv))))


def _samples(n: int, amp: float = 3e-3) -> np.ndarray:
    """Small smooth floor motion (m, m/s) at 1.3 Hz: 5 displacements, velocities of floors 1, 3, 5."""
    t = np.arange(n) * T
    w = 2 * np.pi * 1.3
    return np.array([amp * np.sin(w * t + 0.3 * i) for i in range(5)]
                    + [amp * w * np.cos(w * t + 0.2 * i) for i in range(3)]).T


def test_deferred_advance_same_commands_as_plain_and_as_reference(lab: tuple[PlantContext, Controller]) -> None:
    ctx, K = lab
    names = list(ctx.model.sensor_names)
    Y = _samples(N_SAMPLES)
    ref = zoh_controller_outputs(K, Y, T)
    assert np.abs(ref).max() > 1.0, "the samples should ask for a noticeable force"
    plain, deferred = _core(ctx, K), _core(ctx, K)
    got_plain, got_deferred, story_plain, story_deferred = [], [], [], []
    for k, y in enumerate(Y):
        a = plain.on_sample(names, y.tolist(), k * T, k * T)
        x_before = deferred.controller.xc.copy()
        b = deferred.on_sample(names, y.tolist(), k * T, k * T, defer_advance=True)
        assert a.ok and b.ok and not a.events[1:] and not b.events[1:], (a, b)
        # deferred: the state is still x[k] until complete(), then x[k+1] (that of the plain core)
        np.testing.assert_array_equal(deferred.controller.xc, x_before)
        deferred.complete()
        np.testing.assert_array_equal(deferred.controller.xc, plain.controller.xc)
        deferred.complete()  # a second call is a no-op
        np.testing.assert_array_equal(deferred.controller.xc, plain.controller.xc)
        got_plain.append(a.u)
        got_deferred.append(b.u)
        story_plain.append(a.actuators.achieved)
        story_deferred.append(b.actuators.achieved)
    np.testing.assert_array_equal(np.array(got_deferred), np.array(got_plain))
    np.testing.assert_array_equal(np.array(story_deferred), np.array(story_plain))
    scale = np.abs(ref).max()
    np.testing.assert_allclose(np.array(got_plain), ref, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(np.array(story_plain), np.array([tendon_story_forces(u) for u in ref]), rtol=1e-9,
                               atol=1e-12 * scale)
    assert plain.counts["saturated"] == 0 and deferred.counts["saturated"] == 0
    assert plain.counts["valid"] == deferred.counts["valid"] == N_SAMPLES


def test_next_sample_completes_a_deferred_update(lab: tuple[PlantContext, Controller]) -> None:
    """Without an explicit complete(), each sample still sees the advanced state (on_sample completes first)."""
    ctx, K = lab
    names = list(ctx.model.sensor_names)
    Y = _samples(N_SAMPLES)
    ref = zoh_controller_outputs(K, Y, T)
    c = _core(ctx, K)
    got = [c.on_sample(names, y.tolist(), k * T, k * T, defer_advance=True).u for k, y in enumerate(Y)]
    np.testing.assert_allclose(np.array(got), ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    # also an update left pending when the controller state is read elsewhere (check_stale completes it)
    x_pending = c.controller.xc.copy()
    assert not c.check_stale((N_SAMPLES - 1) * T)
    assert not np.array_equal(c.controller.xc, x_pending)
    plain = _core(ctx, K)
    for k, y in enumerate(Y):
        plain.on_sample(names, y.tolist(), k * T, k * T)
    np.testing.assert_array_equal(c.controller.xc, plain.controller.xc)


def test_deferred_fault_does_not_advance(lab: tuple[PlantContext, Controller]) -> None:
    """A faulty sample between deferred ones leaves the state alone: the commands are those of the clean run."""
    ctx, K = lab
    names = list(ctx.model.sensor_names)
    Y = _samples(20)
    ref = zoh_controller_outputs(K, Y, T)
    c = _core(ctx, K)
    got = []
    for k, y in enumerate(Y):
        if k == 10:
            bad = c.on_sample(names, [math.nan] * len(names), (k - 0.5) * T, (k - 0.5) * T, defer_advance=True)
            assert not bad.ok and not np.any(bad.u)
        got.append(c.on_sample(names, y.tolist(), k * T, k * T, defer_advance=True).u)
    np.testing.assert_allclose(np.array(got), ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


# ---------------------------------------------------------------------------------------------
# monitor_due
# ---------------------------------------------------------------------------------------------


def test_monitor_due_every_sample_and_staggered() -> None:
    topics = list(contract.MONITOR_PHASE)
    assert len(topics) == 9 and len(set(contract.MONITOR_PHASE.values())) == 9
    for k in range(200):
        for t in topics:
            assert contract.monitor_due(k, 1, t) and contract.monitor_due(k, 0, t)
    every = 20
    for t in topics:
        due = [k for k in range(200) if contract.monitor_due(k, every, t)]
        assert due == list(range(contract.MONITOR_PHASE[t], 200, every)), t
    for k in range(200):
        assert sum(contract.monitor_due(k, every, t) for t in topics) <= 1, k
    # every 4th: the phases wrap, and 4 topics cover every sample exactly once
    assert [k for k in range(12) if contract.monitor_due(k, 4, contract.TENDON_TENSION)] == [1, 5, 9]
    # the plant's real-time status (10 Hz: every 100th sample at 1 kHz) falls on a sample no monitoring topic takes
    status = [k for k in range(1000) if contract.monitor_due(k, 100, contract.REALTIME_STATUS)]
    assert status == list(range(8, 1000, 100))
    assert not any(contract.monitor_due(k, every, t) for k in status for t in topics if t != contract.REALTIME_STATUS)
    with pytest.raises(KeyError):
        contract.monitor_due(0, 20, "not/a/topic")


# ---------------------------------------------------------------------------------------------
# fake DAQ timing summary
# ---------------------------------------------------------------------------------------------


def _percentile(x: list[float], p: float) -> float:
    """Linear interpolation between the closest ranks of the sorted values (numpy's default), by hand."""
    s = sorted(x)
    r = p / 100.0 * (len(s) - 1)
    lo = int(math.floor(r))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (r - lo)


def test_timing_summary_by_hand() -> None:
    rng = np.random.default_rng(7)
    n = 300
    due = 10.0 + np.arange(n) * 1e-3
    sent = due + rng.uniform(5e-6, 80e-6, n)
    answered = sent + rng.uniform(100e-6, 900e-6, n)
    not_sent = [3, 50, 299]
    unanswered = [0, 7, 8, 120, 250]
    sent[not_sent] = np.nan
    answered[not_sent] = np.nan  # nothing sent, nothing answered
    answered[unanswered] = np.nan
    got = timing_summary(due, sent, answered)
    delays = [(s - d) * 1e6 for s, d in zip(sent, due) if not math.isnan(s)]
    trips = [(a - s) * 1e6 for a, s in zip(answered, sent) if not (math.isnan(a) or math.isnan(s))]
    assert len(delays) == n - 3 and len(trips) == n - 3 - 5
    for key, vals in (("send_delay_us", delays), ("round_trip_us", trips)):
        st = got[key]
        assert st["samples"] == len(vals)
        for name, p in (("p50", 50), ("p99", 99), ("p999", 99.9)):
            assert st[name] == pytest.approx(_percentile(vals, p), rel=1e-9), (key, name)
        assert st["max"] == pytest.approx(max(vals), rel=1e-12)
    assert got["unanswered"] == 5
    empty = timing_summary(np.zeros(3), np.full(3, np.nan), np.full(3, np.nan))
    assert empty["unanswered"] == 0
    for key in ("send_delay_us", "round_trip_us"):
        assert empty[key] == {"p50": None, "p99": None, "p999": None, "max": None, "samples": 0}


# ---------------------------------------------------------------------------------------------
# control_host.link
# ---------------------------------------------------------------------------------------------


def _stand_ins(plant_composed: bool, controller_composed: bool) -> tuple[SimpleNamespace, SimpleNamespace]:
    plant = SimpleNamespace(composed=plant_composed, lock=object(), local_controller=None,
                            on_local_command=lambda data: None)
    controller = SimpleNamespace(composed=controller_composed, lock=object(), local_plant=None,
                                 on_local_sample=lambda data: None)
    return plant, controller


@pytest.mark.parametrize("plant_composed,controller_composed", [(False, True), (True, False), (False, False)])
def test_link_refuses_nodes_not_built_composed(plant_composed: bool, controller_composed: bool) -> None:
    plant, controller = _stand_ins(plant_composed, controller_composed)
    lock = controller.lock
    with pytest.raises(ValueError, match="composed=True"):
        control_host.link(plant, controller)
    assert plant.local_controller is None and controller.local_plant is None and controller.lock is lock
    bare = SimpleNamespace(on_local_command=lambda data: None)  # a plant without the attribute at all
    with pytest.raises(ValueError, match="composed=True"):
        control_host.link(bare, _stand_ins(True, True)[1])


def test_link_connects_both_ways_and_shares_the_plant_lock() -> None:
    plant, controller = _stand_ins(True, True)
    control_host.link(plant, controller)
    assert controller.lock is plant.lock
    assert controller.local_plant is plant.on_local_command and plant.local_controller is controller.on_local_sample
    plant2, controller2 = _stand_ins(True, True)
    del plant2.lock  # a plant without a lock (both plant nodes have one now): the controller keeps its own
    own = controller2.lock
    control_host.link(plant2, controller2)
    assert controller2.lock is own and plant2.local_controller is controller2.on_local_sample


# ---------------------------------------------------------------------------------------------
# TestbedConfig
# ---------------------------------------------------------------------------------------------


def _cfg(*argv: str):  # noqa: ANN202
    args = build_parser().parse_args(["lab-5story-si", *argv])
    return apply_overrides(load_config(args.config), args)


def test_composition_defaults_and_options() -> None:
    assert _cfg().lockstep and _cfg().composition is None and not _cfg().effective_composition()
    assert _cfg("--no-lockstep").effective_composition()
    assert not _cfg("--no-lockstep", "--no-composition").effective_composition()
    assert _cfg("--no-lockstep", "--composition").effective_composition()
    assert not _cfg("--no-composition").effective_composition()
    with pytest.raises(ConfigError, match="composition"):
        _cfg("--composition")  # lock-step (the default) and composition


def test_composition_in_config_file(tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "c.yaml"
    path.write_text("model: lab-5story-si\nlockstep: false\ncomposition: false\n")
    assert not load_config(str(path)).effective_composition()
    path.write_text("model: lab-5story-si\nlockstep: false\n")
    assert load_config(str(path)).effective_composition()
    path.write_text("model: lab-5story-si\nlockstep: true\ncomposition: false\n")
    assert not load_config(str(path)).effective_composition()
    path.write_text("model: lab-5story-si\nlockstep: true\ncomposition: true\n")
    with pytest.raises(ConfigError, match="composition"):
        load_config(str(path))
    path.write_text("model: lab-5story-si\nlockstep: false\ncomposition: maybe\n")
    with pytest.raises(ConfigError, match="composition"):
        load_config(str(path))
