"""The hot path's fast code (issue 15: the composed host's CPU per DAQ frame) against straightforward computations
written out here, element by element or by plain numpy matrix products (no code of the suite's hot path used):

* ``ActuatorMap.saturate`` of an all-tendon model (its rows a slice) and of a mixed tendon/brace model (its
  rows a mask): the tendon pair model and the brace clip by hand, over random story forces inside and beyond the
  limits; bit-identical, since both are the same IEEE operations per element;
* ``ActuatorMap.saturate`` / ``story_forces`` refuse NaN, inf and wrong sizes as before;
* the discrete controller run by ``ControlCore`` (``defer_advance``, as the node runs it): ``u = C x + D y``,
  ``x+ = A x + B y`` by numpy matrix products over a random sequence, no saturation (the lab model's tendons far
  from their limits);
* ``PlantLoop.set_command`` with the command's efforts as an array view (how the composed bridge now hands them
  over) and as a list: the same held force; NaN in either is malformed, zero force held;
* ``daq_codec``: a frame packed by hand with ``struct`` decodes to its values; a NaN or inf value in a datagram
  (packed by hand, valid CRC) is refused ``value``; ``encode`` refuses a non-finite value and writes the bytes of
  the hand-packed frame;
* ``PlausibilityCheck.check_rate`` (the second check of a sample, its values checked already) against the rate rule
  written out, and equal to ``check``;
* ``ros_runtime.clock_now_ns`` (the stamps without an ``rclpy`` ``Time``): the system clock off simulation time,
  the simulation time when on, the steady clock.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import replace

import numpy as np
import pytest
from active_controller.core import ControlCore
from active_controller.validation import PlantContext
from hybrid_common.actuation import ActuationError, ActuatorMap
from hybrid_common.discretisation import discretise
from hybrid_common.model import load_model
from hybrid_common.plant import Controller
from structure_sim.daq_codec import ACTUATOR_FRAME, SENSOR_FRAME, DecodeError, decode, encode
from structure_sim.plant_loop import PlantLoop

MODEL = "lab-5story-si"


def _saturate_by_hand(model, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
    """Per actuator: a brace clipped to +-limit; a tendon pair with pretension P, limit L at angle theta:
    T_a = min(max(P + s / (2 cos), 0), L), T_b = min(max(P - s / (2 cos), 0), L), achieved (T_a - T_b) cos."""
    achieved, tensions, saturated = [], [], []
    for a, si in zip(model.actuators, s.tolist()):
        if a.type == "tendon":
            c = math.cos(math.radians(a.angle_deg))
            half = si / (2.0 * c)
            ta = min(max(a.pretension + half, 0.0), a.force_limit)
            tb = min(max(a.pretension - half, 0.0), a.force_limit)
            got = (ta - tb) * c
            tensions.append((ta, tb))
        else:
            got = min(max(si, -a.force_limit), a.force_limit)
            tensions.append((math.nan, math.nan))
        achieved.append(got)
        saturated.append(abs(got - si) > 1e-12 * max(1.0, abs(si)))
    return np.array(achieved), np.array(tensions), np.array(saturated)


def _story_forces(rng: np.random.Generator, model, n: int) -> np.ndarray:  # noqa: ANN001
    """Random story forces: most inside the actuators' reach, some far beyond (saturating)."""
    reach = np.array([a.force_limit for a in model.actuators])
    return rng.uniform(-1.0, 1.0, (n, len(reach))) * reach * rng.choice([0.3, 1.0, 3.0], (n, 1))


@pytest.mark.parametrize("mixed", [False, True], ids=["all_tendons", "tendons_and_braces"])
def test_saturate_equals_the_pair_model_by_hand(mixed: bool) -> None:
    model = load_model(MODEL)
    if mixed:  # stories 2 and 4 with braces: its tendon rows a mask
        acts = tuple(replace(a, type="brace") if a.story in (2, 4) else a for a in model.actuators)
        model = replace(model, actuators=acts)
    amap = ActuatorMap(model)
    assert isinstance(amap._t_rows, slice) is not mixed  # the slice (no masks) exactly for all tendons
    rng = np.random.default_rng(15)
    n_sat = 0
    for s in _story_forces(rng, model, 400):
        cmd = amap.saturate(s)
        achieved, tensions, saturated = _saturate_by_hand(model, s)
        np.testing.assert_array_equal(cmd.requested, s)
        np.testing.assert_array_equal(cmd.achieved, achieved)
        np.testing.assert_array_equal(cmd.tensions, tensions)  # NaN rows of braces compare equal
        np.testing.assert_array_equal(cmd.saturated, saturated)
        n_sat += int(saturated.any())
        # a list and a read-only view give the same (the in-process command arrives as a view into its bytes)
        view = np.frombuffer(s.tobytes(), dtype="<f8")
        np.testing.assert_array_equal(amap.saturate(view).achieved, achieved)
        np.testing.assert_array_equal(amap.saturate(s.tolist()).achieved, achieved)
    assert 50 < n_sat < 400, "some commands should saturate, not all"


def test_saturate_still_refuses_bad_input() -> None:
    amap = ActuatorMap(load_model(MODEL))
    for bad in ([1.0, 2.0, math.nan, 0.0, 0.0], np.array([0.0, math.inf, 0.0, 0.0, 0.0])):
        with pytest.raises(ActuationError, match="NaN or inf"):
            amap.saturate(bad)
    with pytest.raises(ActuationError, match="expected 5 values, got 4"):
        amap.saturate(np.zeros(4))
    with pytest.raises(ActuationError, match="expected 5 values, got 6"):
        amap.saturate(np.zeros((2, 3)))  # flattened, as before
    with pytest.raises(ActuationError, match="NaN or inf"):
        amap.story_forces(np.array([math.nan] * 5))


def test_core_commands_equal_the_discrete_law_by_matrix_products() -> None:
    """``u[k] = C x[k] + D y[k]``, ``x[k+1] = A x[k] + B y[k]`` by numpy products over 300 random samples,
    against the core as the node runs it (the state update deferred until the command is out)."""
    model = load_model(MODEL)
    ctx = PlantContext(model, np.zeros(len(model.devices)))
    rng = np.random.default_rng(150)
    ny, nu, nx = len(model.sensor_names), len(model.input_names), 6
    # a stable random controller, small enough gains that the lab tendons never saturate
    Ac = -np.diag(rng.uniform(5.0, 40.0, nx)) + 0.5 * rng.standard_normal((nx, nx))
    K = Controller(Ac, rng.standard_normal((nx, ny)), 20.0 * rng.standard_normal((nu, nx)),
                   50.0 * rng.standard_normal((nu, ny)))
    T = 1e-3
    d = discretise(K, T)
    amap = ActuatorMap(model)
    core = ControlCore(ctx, K, T, stale_timeout=1.0, actuator_map=amap.command)
    names = list(model.sensor_names)
    x = np.zeros(nx)
    for k in range(300):
        y = rng.uniform(-2e-3, 2e-3, ny)
        u_ref = d.Cd @ x + d.Dd @ y
        x = d.Ad @ x + d.Bd @ y
        r = core.on_sample(names, np.frombuffer(y.tobytes(), dtype="<f8"), k * T, k * T, defer_advance=True)
        core.complete()
        assert r.ok, r.reason
        np.testing.assert_allclose(r.u, u_ref, rtol=1e-12, atol=1e-12 * np.abs(u_ref).max())
        assert not r.actuators.saturated.any()
    assert core.counts["valid"] == 300 and core.counts["saturated"] == 0


def test_plant_loop_takes_an_array_view_as_a_list() -> None:
    model = load_model(MODEL)
    names = [a.name for a in model.actuators]
    loop_a = PlantLoop(model, 1e-3, np.zeros(1), record=False)
    loop_b = PlantLoop(model, 1e-3, np.zeros(1), record=False)
    rng = np.random.default_rng(1500)
    for s in _story_forces(rng, model, 50):
        view = np.frombuffer(s.tobytes(), dtype="<f8")  # read-only, as the CDR decoder gives it
        assert loop_a.set_command(list(names), view) is None
        assert loop_b.set_command(list(names), s.tolist()) is None
        np.testing.assert_array_equal(loop_a.story_forces, loop_b.story_forces)
        reach = np.array([a.force_limit * math.cos(math.radians(a.angle_deg)) for a in model.actuators])
        np.testing.assert_array_equal(loop_a.story_forces, np.minimum(np.maximum(s, -reach), reach))
    assert loop_a.counters.clipped == loop_b.counters.clipped > 0
    for bad in (np.array([0.0, math.nan, 0.0, 0.0, 0.0]), [0.0, 0.0, math.inf, 0.0, 0.0]):
        assert loop_a.set_command(list(names), bad) == "effort contains NaN or inf"
        np.testing.assert_array_equal(loop_a.story_forces, np.zeros(len(names)))
    assert loop_a.counters.malformed == 2


HEADER = struct.Struct("<4sBBHIIId")  # magic, version, type, count, link, seq, ref_seq, timestamp (daq_protocol.md)


def _frame_by_hand(ftype: int, seq: int, t: float, values: list[float], ref: int, link: int) -> bytes:
    body = HEADER.pack(b"HSDQ", 2, ftype, len(values), link, seq, ref, t) + struct.pack(f"<{len(values)}d", *values)
    return body + struct.pack("<I", zlib.crc32(body))


def test_codec_against_frames_packed_by_hand() -> None:
    rng = np.random.default_rng(15000)
    values = rng.standard_normal(24).tolist()
    data = _frame_by_hand(SENSOR_FRAME, 7, 0.125, values, 0, 0xABCD)
    frame = decode(data)
    assert (frame.type, frame.seq, frame.timestamp, frame.link) == (SENSOR_FRAME, 7, 0.125, 0xABCD)
    assert list(frame.values) == values
    assert encode(SENSOR_FRAME, 7, 0.125, np.array(values), link=0xABCD) == data
    assert encode(ACTUATOR_FRAME, 8, 0.5, values[:5], 7, link=3) == _frame_by_hand(ACTUATOR_FRAME, 8, 0.5, values[:5],
                                                                                    7, 3)
    for bad in (math.nan, math.inf, -math.inf):
        vals = values[:]
        vals[11] = bad
        with pytest.raises(DecodeError) as exc:
            decode(_frame_by_hand(SENSOR_FRAME, 9, 0.25, vals, 0, 1))
        assert exc.value.reason == "value"
        with pytest.raises(ValueError, match="must be finite"):
            encode(SENSOR_FRAME, 9, 0.25, np.array(vals))


def test_clock_now_ns_reads_what_now_reads() -> None:
    """``clock_now_ns``: the system clock for a system clock and a ROS clock off simulation time (bracketed by
    ``time.time_ns`` reads), the simulation time when that is on, the steady clock through ``now()``."""
    import time

    from hybrid_common.ros_runtime import clock_now_ns
    from rclpy.clock import Clock, ClockType, ROSClock
    from rclpy.time import Time

    for clock in (Clock(clock_type=ClockType.SYSTEM_TIME), ROSClock()):
        before = time.time_ns()
        got = clock_now_ns(clock)
        after = time.time_ns()
        assert before <= got <= after
        assert abs(clock.now().nanoseconds - got) < 1_000_000_000  # the same clock (not a monotonic one)
    sim = ROSClock()
    sim._set_ros_time_is_active(True)  # what rclpy's TimeSource does with use_sim_time
    sim.set_ros_time_override(Time(seconds=12, nanoseconds=500_000_000, clock_type=ClockType.ROS_TIME))
    assert clock_now_ns(sim) == 12_500_000_000 == sim.now().nanoseconds
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    before = time.monotonic_ns()
    got = clock_now_ns(steady)
    after = time.monotonic_ns()
    assert before <= got <= after


def test_plausibility_rate_part_alone() -> None:
    """``check_rate`` (the core's second check of a sample whose values passed) against the rule written out:
    ``|y_i - y_prev_i| > rate_i dt + allowance_i`` names the first such signal; and it equals ``check``."""
    from active_controller.plausibility import FAULT_IMPLAUSIBLE_RATE, Limits, PlausibilityCheck

    rng = np.random.default_rng(151)
    n = 8
    lim = Limits(tuple(f"s{i}" for i in range(n)), np.full(n, 10.0), rng.uniform(1.0, 5.0, n),
                 rng.uniform(0.0, 0.01, n), "test")
    pc = PlausibilityCheck(lim)
    faults = 0
    for _ in range(500):
        y_prev, y = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        dt = float(rng.uniform(1e-3, 0.5))
        first = next((i for i in range(n) if abs(y[i] - y_prev[i]) > lim.rate[i] * dt + lim.allowance[i]), None)
        got = pc.check_rate(y, y_prev, dt)
        assert got == pc.check(y, y_prev, dt)
        if first is None:
            assert got is None
        else:
            faults += 1
            assert got is not None and got[0] == FAULT_IMPLAUSIBLE_RATE and got[1].startswith(f"s{first} changed")
    assert 50 < faults < 500
