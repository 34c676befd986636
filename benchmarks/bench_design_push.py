"""Benchmark: what a controller switch (a design push: new K and p) costs the hot path, at 200, 500, 1000 Hz.

A hot-path thread answers the sample clock with ``ControlCore.on_sample`` under a lock (as the bridge's reader
thread does composed with the plant) while the main thread prepares the lab building's second design (10 % of every
device's range, gamma 40: validation, discretisation, plausibility limits, actuator capacity) and swaps it in:

* ``worker``: as the node does it: :class:`active_controller.off_hot_path.Preparer`'s worker process, then the swap
  under the lock;
* ``under lock``: as before issue 18: the whole preparation under the lock.

Printed per rate and way: the preparation's duration (samples), the samples that waited for the lock longer than
a period (under the lock one sample waits for the whole preparation and the ones after it start late), the longest
lock wait, and the samples late for any reason (answered more than a period after they were due; the machine's
load included) during the switch and in as many samples before it.

Usage: ``python benchmarks/bench_design_push.py [--rates 200 500 1000]``.  Prints figures; not a test.
"""

from __future__ import annotations

import argparse
import math
import threading
import time

import numpy as np
from active_controller.core import ControlCore, PreparedController
from active_controller.off_hot_path import Preparer, SwitchJob, prepare_switch
from active_controller.parameters import CONTROLLER_PARAMETERS
from active_controller.validation import PlantContext
from hybrid_common.actuation import ActuatorMap
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a


def motion(k: int, T: float, amp: float = 0.004) -> np.ndarray:
    w, t = 2 * math.pi * 1.5, k * T
    return np.array([amp * (1 + 0.2 * i) * math.sin(w * t + 0.1 * i) for i in range(5)]
                    + [amp * (1 + 0.2 * i) * w * math.cos(w * t + 0.1 * i) for i in (0, 2, 4)])


def run(core: ControlCore, T: float, prepare, in_lock: bool) -> dict[str, float]:  # noqa: ANN001
    lock, stop = threading.Lock(), threading.Event()
    n_max = round(60 / T)
    late, wait = np.zeros(n_max), np.zeros(n_max)
    names = core.plant.model.sensor_names
    t0 = time.perf_counter() + 0.05
    count = [0]

    def hot() -> None:
        for k in range(n_max):
            if stop.is_set():
                break
            due = t0 + k * T
            if (left := due - time.perf_counter()) > 0:
                time.sleep(left)
            before = time.perf_counter()
            with lock:
                wait[k] = time.perf_counter() - before
                core.on_sample(names, motion(k, T), k * T, k * T)
            late[k] = time.perf_counter() - due
            count[0] = k + 1

    th = threading.Thread(target=hot, daemon=True)
    th.start()
    time.sleep(1.55)
    t_a = time.perf_counter()
    if in_lock:
        with lock:
            ready, sup, _ = prepare()
            core.install(ready, "b")
            core.set_limits(sup.limits)
    else:
        ready, sup, _ = prepare()
        with lock:
            core.install(ready, "b")
            core.set_limits(sup.limits)
    assert isinstance(ready, PreparedController)
    t_b = time.perf_counter()
    time.sleep(0.2)
    stop.set()
    th.join()
    k0, k1 = math.floor((t_a - t0) / T), math.floor((t_b - t0) / T) + 2
    n = k1 - k0 + 1
    return {"samples": k1 - k0, "made_late": int(np.sum(wait[k0:k1 + 1] > T)),
            "max_wait_ms": float(wait[:count[0]].max() * 1e3), "late_any": int(np.sum(late[k0:k1 + 1] > T)),
            "late_before": int(np.sum(late[max(0, k0 - n):k0] > T))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0])
    args = ap.parse_args()
    model = load_model("lab-5story-si")
    ctx = PlantContext(model, np.zeros(len(model.devices)))
    K_a = solve_step_a(ctx.sp, 50.0).controller
    p_b = np.array([0.1 * d.upper for d in model.devices])
    K_b = solve_step_a(standard_plant(build_plant(model), p_b), 40.0).controller
    settings = {r.name: r.default for r in CONTROLLER_PARAMETERS}
    preparer = Preparer()
    while preparer.state() == "starting":
        time.sleep(0.05)
    try:
        for rate in args.rates:
            T = 1.0 / rate
            job = SwitchJob(model, ctx, K_a, K_b, p_b, ctx.actuator, ctx.delay, T, "zoh", True, True, settings,
                            ActuatorMap(model).max_story_force)
            for way, prep, in_lock in (("worker", lambda j=job: preparer.submit(j).result(timeout=120), False),
                                       ("under lock", lambda j=job: prepare_switch(j), True)):
                r = run(ControlCore(ctx, K_a, T), T, prep, in_lock)
                print(f"{rate:6g} Hz {way:10s}: switch {r['samples']:5d} samples, waited for the lock "
                      f"{r['made_late']:4d}, longest lock wait {r['max_wait_ms']:8.3f} ms; late for any reason "
                      f"{r['late_any']:4d} (in as many before: {r['late_before']})")
    finally:
        preparer.shutdown()


if __name__ == "__main__":
    main()
