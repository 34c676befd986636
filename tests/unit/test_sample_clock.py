"""ROS-free tests of the free-running sample clock (``structure_sim.sample_clock``) and of the plant's ``p`` change
prepared beside it (``PlantLoop.prepare_p`` / ``install_p``): the accounting against hand-computed deadlines, the
thread against the wall clock and the lock, the swapped-in plant against one built with the new ``p``."""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
import pytest
from hybrid_common.evaluation_model import load_evaluation_model
from hybrid_common.hot_path_thread import HOT_PATH_THREAD_NAME, thread_name
from hybrid_common.model import ModelError, load_model
from structure_sim.plant_loop import PlantLoop
from structure_sim.sample_clock import CLOCK_THREAD_NAME, FreeRunningClock, SampleClockThread
from structure_sim.simulation import StructureSimulator

MODEL = load_model("lab-5story-si")
T = 1e-3


def test_clock_takes_each_sample_at_its_deadline_and_counts_late_and_lost():
    clock = FreeRunningClock(T, max_catch_up=5)
    clock.start(10.0)
    taken: list[float] = []
    take = lambda: taken.append(len(taken) + 1) or True  # noqa: E731
    assert clock.next_due() == pytest.approx(10.001)
    assert clock.tick(10.0005, take) == 0 and taken == []  # sample 1 not due yet
    assert clock.tick(10.001, take) == 0 and taken == [1]  # exactly at its deadline
    assert (clock.late, clock.lost) == (0, 0)
    # at 10.0035: sample 2 (due 10.002, 1.5 periods ago: late) and 3 (due 10.003, half a period ago: on time)
    assert clock.tick(10.0035, take) == 0 and taken == [1, 2, 3] and (clock.late, clock.lost) == (1, 0)
    # a stall to 10.0135: samples 4..13 due; 5 taken (4..8, each more than a period late), 5 periods lost
    assert clock.tick(10.0135, take) == 5 and len(taken) == 8
    assert (clock.late, clock.lost) == (6, 5)
    assert clock.next_due() == pytest.approx(10.014)  # re-anchored: the next sample one period after now's slot
    assert clock.tick(10.014, take) == 0 and len(taken) == 9 and (clock.late, clock.lost) == (6, 5)


def test_clock_stops_taking_and_counting_when_the_run_ends():
    clock = FreeRunningClock(T, max_catch_up=5)
    clock.start(0.0)
    calls = []

    def take() -> bool:
        calls.append(1)
        return len(calls) < 2  # the run ends with the second sample

    assert clock.tick(0.0095, take) == 0  # 9 due, the run over after 2: nothing lost
    assert len(calls) == 2 and clock.lost == 0
    with pytest.raises(ValueError, match="period"):
        FreeRunningClock(0.0, 5)


def test_clock_thread_keeps_the_wall_clock_under_the_lock_and_catches_up_after_a_stall():
    lock = threading.Lock()
    clock = FreeRunningClock(2e-3, max_catch_up=5)
    stamps: list[float] = []
    held: list[bool] = []
    names: list[str] = []

    def tick() -> bool:
        held.append(lock.locked())
        if not names:
            names.append(thread_name(os.getpid(), threading.get_native_id()))
        return clock.tick(time.monotonic(), lambda: stamps.append(time.monotonic()) or True) >= 0

    th = SampleClockThread(clock, lock, tick, lambda exc: False, lambda why: None)
    try:
        time.sleep(0.05)
        assert th.alive() and stamps == []  # made, waiting for the run's start
        t0 = time.monotonic()
        clock.start(t0)
        th.go()
        time.sleep(0.2)
        with lock:  # the executor's callback holds the shared lock for 6 periods: no sample meanwhile
            n_before = len(stamps)
            time.sleep(0.012)
            assert len(stamps) == n_before
        time.sleep(0.1)
    finally:
        assert th.stop()
    assert not th.alive() and all(held)
    if sys.platform.startswith("linux"):
        assert names == [HOT_PATH_THREAD_NAME]
    assert threading.current_thread().name != CLOCK_THREAD_NAME
    # before the hold, every sample taken no earlier than its absolute deadline t0 + k T (no drift: the time a tick
    # takes is not added to the period), and the wall clock kept: taken, or counted lost, for the whole span
    early = np.asarray(stamps[:n_before]) - (t0 + 2e-3 * np.arange(1, n_before + 1))
    assert n_before >= 10 and np.all(early >= -1e-6), early.min()
    span = stamps[-1] - t0
    assert len(stamps) + clock.lost >= round(span / 2e-3) - 1
    assert clock.late >= 1  # the samples due during the 12 ms hold were taken late (at most 5 at once)


def test_clock_thread_reports_a_failing_tick_and_ends_when_told():
    lock = threading.RLock()
    errors: list[BaseException] = []

    def tick() -> bool:
        raise RuntimeError("boom")

    def on_error(exc: BaseException) -> bool:
        errors.append(exc)
        return len(errors) < 3  # goes on twice, then ends the thread

    clock = FreeRunningClock(1e-3, 5)
    clock.start(time.monotonic())
    th = SampleClockThread(clock, lock, tick, on_error, lambda why: None)
    th.go()
    deadline = time.monotonic() + 5.0
    while th.alive() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not th.alive() and len(errors) == 3 and str(errors[0]) == "boom"


@pytest.mark.parametrize("evaluation", [None, "lab-5story-si-table"])
def test_prepare_p_leaves_the_plant_running_and_install_p_gives_the_new_plant(evaluation):
    ev = load_evaluation_model(evaluation) if evaluation else None
    ag = 0.5 * np.sin(np.arange(400) * 0.05)
    loop = PlantLoop(MODEL, T, ag, np.zeros(len(MODEL.devices)), evaluation=ev, seed=3)
    twin = PlantLoop(MODEL, T, ag, np.zeros(len(MODEL.devices)), evaluation=ev, seed=3)
    for _ in range(50):
        loop.advance()
        twin.advance()
    p_new = np.array([0.3 * d.upper for d in MODEL.devices])
    prepared = loop.prepare_p(p_new)
    for _ in range(20):  # the plant runs on, unchanged, while the change is prepared
        loop.advance()
        twin.advance()
    np.testing.assert_array_equal(loop.sim.x, twin.sim.x)
    np.testing.assert_array_equal(loop.sim.p, np.zeros(len(MODEL.devices)))
    x, k = loop.sim.x.copy(), loop.sim.k
    loop.install_p(prepared)
    twin.sim.set_p(p_new)  # the way it was done before: the same plant
    np.testing.assert_array_equal(loop.sim.x, x)
    assert loop.sim.k == k and "x" not in prepared and "k" not in prepared
    np.testing.assert_array_equal(loop.sim.p, p_new)
    for _ in range(30):
        loop.advance()
        twin.advance()
    np.testing.assert_allclose(loop.sim.x, twin.sim.x, rtol=0, atol=0)
    if evaluation is None:  # independently: the design model's plant built with p_new from the start
        ref = StructureSimulator(MODEL, T, p_new)
        np.testing.assert_allclose(loop.sim.Phi, ref.Phi)
        np.testing.assert_allclose(loop.sim.K, ref.K)
    with pytest.raises(ModelError):
        loop.prepare_p(p_new + np.array([2 * d.upper + 1.0 for d in MODEL.devices]))
    np.testing.assert_array_equal(loop.sim.p, p_new)  # a refused change leaves the plant as it was
