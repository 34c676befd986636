"""A controller switch (new K and p: validation, discretisation, limits, capacity) costs the hot path at most one
sample: the work runs in :class:`active_controller.off_hot_path.Preparer`'s worker process and only the swap takes
the lock the hot path answers under (issue 18, item 4).

A hot-path thread answers a 500 Hz sample clock with :meth:`ControlCore.on_sample` under a lock, the way the
bridge's reader thread does composed with the plant.  What the switch costs the hot path is the work it does while
holding the lock the hot path answers under: the CPU time of the switching thread under the lock, which must stay
under one sample period, so at most one sample waits for it.  The samples that waited for the lock longer than a
period, and the machine's own late samples, are printed: on a busy machine a thread preempted while it holds the lock
makes samples wait for reasons of the machine's own.  The same switch done the old way, prepared
under the lock, holds the hot path for the whole preparation: the test can tell.  ``benchmarks/bench_design_push.py``
prints the figures at several rates.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from active_controller.core import ControlCore, PreparedController
from active_controller.off_hot_path import Preparer, SwitchJob, prepare_switch
from active_controller.parameters import CONTROLLER_PARAMETERS
from active_controller.validation import PlantContext
from hybrid_common.actuation import ActuatorMap
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a

RATE = 500.0
T = 1.0 / RATE
SETTINGS = {r.name: r.default for r in CONTROLLER_PARAMETERS}


def motion(k: int, amp: float = 0.004) -> np.ndarray:
    """Floor motion (m, m/s) at sample k: displacements of floors 1-5 at 1.5 Hz, exact velocities of 1, 3, 5."""
    w, t = 2 * math.pi * 1.5, k * T
    x = [amp * (1 + 0.2 * i) * math.sin(w * t + 0.1 * i) for i in range(5)]
    v = [amp * (1 + 0.2 * i) * w * math.cos(w * t + 0.1 * i) for i in (0, 2, 4)]
    return np.array(x + v)


class HotPath:
    """A thread answering the sample clock under ``lock`` (see the module docstring)."""

    def __init__(self, core: ControlCore, lock: threading.Lock, n: int) -> None:
        self.core, self.lock, self.n = core, lock, n
        self.lateness = np.full(n, math.inf)
        self.wait = np.zeros(n)  # time each sample waited for the lock (s)
        self.t0 = 0.0
        self.ok = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        names = self.core.plant.model.sensor_names
        for k in range(self.n):
            if self.stop.is_set():
                self.n = k
                break
            due = self.t0 + k * T
            if (left := due - time.perf_counter()) > 0:
                time.sleep(left)
            before = time.perf_counter()
            with self.lock:
                self.wait[k] = time.perf_counter() - before
                r = self.core.on_sample(names, motion(k), k * T, k * T)
            self.ok += r.ok
            self.lateness[k] = time.perf_counter() - due

    def start(self) -> None:
        self.t0 = time.perf_counter() + 0.05
        self.thread.start()

    def sample_at(self, t: float) -> int:
        return max(0, math.floor((t - self.t0) / T))

    def late(self, first: int, last: int) -> int:
        return int(np.sum(self.lateness[first:last + 1] > T))


def _switch_under_load(prepare: Callable[[], object], lock: threading.Lock, core: ControlCore,
                       in_lock: bool) -> tuple[int, int, int, float, HotPath]:
    """Samples from 1.5 s before a switch to 0.2 s after it; (samples that waited for the lock longer than a period
    while the switch was made, late samples of the machine's own expected in as many at the rate of the 1.4 s before
    it (both reported), samples the switch took, the CPU time (s) the switching thread spent holding the hot path's
    lock, the hot path)."""
    hot = HotPath(core, lock, round(60 * RATE))
    hot.start()
    time.sleep(1.55)
    t_start = time.perf_counter()
    if in_lock:  # the old way: the whole preparation under the hot path's lock
        with lock:
            held_from = time.thread_time()
            ready, sup, inv = prepare()  # type: ignore[misc]
            assert isinstance(ready, PreparedController) and sup is not None
            core.install(ready, "switched")
            core.set_limits(sup.limits)
            core.set_truth(sup.truth, restart=False)
            held = time.thread_time() - held_from
    else:
        ready, sup, inv = prepare()  # type: ignore[misc]
        assert isinstance(ready, PreparedController) and sup is not None
        with lock:  # reference swaps only
            held_from = time.thread_time()
            core.install(ready, "switched")
            core.set_limits(sup.limits)
            core.set_truth(sup.truth, restart=False)
            held = time.thread_time() - held_from
    t_end = time.perf_counter()
    time.sleep(0.2)
    hot.stop.set()
    hot.thread.join(10.0)
    k0, k1 = hot.sample_at(t_start), hot.sample_at(t_end) + 2
    first = round(0.1 * RATE)
    rate = hot.late(first, k0 - 1) / (k0 - first)  # the machine's own late samples per sample
    return int(np.sum(hot.wait[k0:k1 + 1] > T)), math.ceil(rate * (k1 - k0 + 1)), k1 - k0, held, hot


def _wait_ready(preparer: Preparer) -> None:
    """Until the worker process is up (its imports done), at most 60 s."""
    end = time.monotonic() + 60.0
    while preparer.state() == "starting" and time.monotonic() < end:
        time.sleep(0.05)
    assert preparer.state() == "ready"


@pytest.mark.timeout(120)
def test_a_switch_prepared_in_the_worker_costs_the_hot_path_at_most_one_sample() -> None:
    model = load_model("lab-5story-si")
    ctx = PlantContext(model, np.zeros(len(model.devices)))
    K_a = solve_step_a(ctx.sp, 50.0).controller
    p_b = np.array([0.1 * d.upper for d in model.devices])
    K_b = solve_step_a(standard_plant(build_plant(model), p_b), 40.0).controller
    job = SwitchJob(model, ctx, K_a, K_b, p_b, ctx.actuator, ctx.delay, T, "zoh", True, True, SETTINGS,
                    ActuatorMap(model).max_story_force)
    preparer = Preparer()
    try:
        _wait_ready(preparer)
        lock = threading.Lock()
        core = ControlCore(ctx, K_a, T)
        late, base, took, held, hot = _switch_under_load(lambda: preparer.submit(job).result(timeout=60), lock,
                                                         core, in_lock=False)
        print(f"worker: switch took {took} samples, lock held {held * 1e6:.0f} us of CPU, {late} samples waited for "
              f"the lock longer than a period (max {hot.wait.max() * 1e3:.3f} ms); the machine's own late samples "
              f"expected in as many: {base}")
        assert took >= 3, "the preparation was too quick to tell"
        # the work the switch does where the hot path waits for it: under a period, so at most one sample waits for
        # it (CPU time: a switching thread preempted by another process while it holds the lock is the machine's
        # delay, counted in the wall-clock figures printed above, not work of the switch)
        assert held < T, (held, late, took)
        assert core.design_id == "switched" and core.plant.p is not ctx.p and hot.ok == hot.n
        # the same switch prepared under the lock: the hot path waits for all of it
        core = ControlCore(ctx, K_a, T)
        late_old, _, took_old, held_old, hot_old = _switch_under_load(lambda: prepare_switch(job), lock, core,
                                                                      in_lock=True)
        print(f"under the lock: switch took {took_old} samples, lock held {held_old * 1e3:.1f} ms of CPU, max lock "
              f"wait {hot_old.wait.max() * 1e3:.1f} ms")
        assert held_old > 10 * T and hot_old.wait.max() > 0.5 * took_old * T and late_old >= 1, (held_old, late_old)
    finally:
        preparer.shutdown()


@pytest.mark.timeout(120)
def test_shutdown_ends_the_worker_process_at_once() -> None:
    """The node's exit does not wait for a low-priority worker to get the CPU: shutdown ends it (its pid gone from
    the process table within the shutdown itself)."""
    import os

    preparer = Preparer()
    try:
        _wait_ready(preparer)
        pids = preparer.worker_pids()
        assert len(pids) == 1 and os.path.exists(f"/proc/{pids[0]}")
    finally:
        t0 = time.monotonic()
        preparer.shutdown()
        took = time.monotonic() - t0
    assert not os.path.exists(f"/proc/{pids[0]}"), "the worker process outlived the shutdown"
    assert preparer.worker_pids() == [] and preparer.state() == "thread", took


@pytest.mark.timeout(120)
def test_the_worker_process_ends_with_a_killed_node() -> None:
    """A node killed with SIGKILL runs no shutdown: its worker ends anyway (the parent-death signal), not left
    waiting for work (seen: workers of killed controllers still there 45 minutes later)."""
    import os
    import subprocess
    import sys

    script = ("import os, signal, sys, time\n"
              "from active_controller.off_hot_path import Preparer\n"
              "p = Preparer()\n"
              "t0 = time.monotonic()\n"
              "while p.state() != 'ready' and time.monotonic() - t0 < 60: time.sleep(0.05)\n"
              "print(p.worker_pids()[0], flush=True)\n"
              "os.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=90)
    assert r.returncode == -9, (r.returncode, r.stderr[-2000:])
    pid = int(r.stdout.split()[0])
    deadline = time.monotonic() + 10.0
    while os.path.exists(f"/proc/{pid}") and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = os.path.exists(f"/proc/{pid}") and "Z" not in open(f"/proc/{pid}/stat").read().split()[2]
    assert not alive, f"the worker {pid} outlived its killed node"
