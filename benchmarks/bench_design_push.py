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

``--composed``: the same push to the composed free-running testbed (``hybrid-control-host --plant sim``: the sim's
sample clock on its own thread, the controller's parameter service on the executor beside it) at each rate, a run
without a push beside a run with one (the lab building's second design pushed 1.5 s into an 8 s run, as
``hybrid-design-node`` does).  Printed per run, from the sim's summary: samples taken more than a period after they
were due (``samples_late``) and lost to a stall (``tick_overruns``); for the push, from the controller's status, the
preparation's wall time and the samples answered meanwhile (before issue 18 the executor waited for the
preparation: none).

Usage: ``python benchmarks/bench_design_push.py [--rates 200 500 1000] [--composed]``.  Prints figures; not a
test.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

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


def composed(rate: float, push: bool, tmp: Path, domain: int, duration: float = 8.0) -> dict[str, float]:
    """One composed free-running run (see the module docstring): the sim's late/lost samples and, with ``push``,
    the switch's preparation time (s) and the samples answered during it."""
    import yaml
    from design_push import design_push_params, second_design
    from diagnostic_msgs.msg import DiagnosticArray
    from hybrid_common.design_io import controller_to_dict, save_design
    from ros_harness import BIN, TopicObserver, ros_env
    from sensor_msgs.msg import JointState

    model = load_model("lab-5story-si")
    p0 = np.zeros(len(model.devices))
    design = tmp / "design_a.yaml"
    save_design(design, {"model": model.name, "mode": "active", "gamma1": 50.0, "design_id": "bench-a",
                         "p": model.p_to_dict(p0), "controller": controller_to_dict(
                             solve_step_a(standard_plant(build_plant(model), p0), 50.0).controller,
                             model.sensor_names, model.input_names)}, model)
    summary = tmp / f"sim_{rate:g}_{push}.json"
    params = {"/structure_sim": {"ros__parameters": {
        "design_file": str(design), "sample_rate": rate, "duration": duration, "pga_g": 0.1, "exit_on_end": True,
        "wait_for_subscribers": 1, "wait_timeout": 120.0, "summary_file": str(summary), "monitor_rate": 20.0}},
        "/active_controller": {"ros__parameters": {"design_file": str(design), "sample_rate": rate,
                                                   "monitor_rate": 20.0, "stale_timeout": 0.5}}}
    params_file = tmp / "host.params.yaml"
    params_file.write_text(yaml.safe_dump(params))
    host = subprocess.Popen([str(BIN / "hybrid-control-host"), "--plant", "sim", "--ros-args", "--params-file",
                             str(params_file)], env=ros_env(tmp, domain), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    out: dict[str, float] = {}
    try:
        with TopicObserver(domain, "bench_design_push") as obs:
            status = obs.subscribe("/controller/status", DiagnosticArray)

            def st() -> dict[str, str]:
                return {kv.key: kv.value for kv in status[-1].status[0].values} if status else {}

            obs.spin_until(lambda: st().get("switch_worker") == "ready", 60.0)
            obs.subscribe("/structure/sensors", JointState)  # the sim's start gate
            obs.spin_for(1.5)
            if push:
                p_b, K_b = second_design(model.name)
                obs.set_parameters_atomically("/active_controller", design_push_params(model.name, K_b, p_b, "b"))
                # done: the status names the switch's outcome (before issue 18: no such key, the new design_id)
                obs.spin_until(lambda: st().get("switch") in ("switched", "refused") or st().get("design_id") == "b",
                               30.0)
                obs.spin_for(0.1)
                values = st()
                out["prepare_s"] = float(values.get("switch_prepare_s", "nan"))
                out["answered"] = float(values.get("switch_samples", "nan"))
            host.wait(timeout=duration + 60)
    finally:
        if host.poll() is None:
            host.kill()
            host.wait()
    sim = json.loads(summary.read_text())
    out.update(late=sim.get("samples_late", math.nan), lost=sim.get("tick_overruns", math.nan),
               samples=sim.get("samples", 0))
    return out


def composed_main(rates: list[float]) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the shared ROS harness
    from ros_harness import claim_domain

    with claim_domain() as domain, tempfile.TemporaryDirectory() as d:
        for rate in rates:
            for push in (False, True):
                r = composed(rate, push, Path(d), domain)
                text = (f"{rate:6g} Hz composed {'push' if push else 'no push'}: {r['samples']} samples, late by "
                        f"more than a period {r['late']}, lost to stalls {r['lost']}")
                if push:
                    text += (f"; switch prepared in {r['prepare_s'] * 1e3:.0f} ms, {r['answered']:.0f} samples "
                             f"answered meanwhile ({rate * r['prepare_s']:.0f} due)")
                print(text, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0])
    ap.add_argument("--composed", action="store_true", help="the composed free-running testbed (see above)")
    args = ap.parse_args()
    if args.composed:
        composed_main(args.rates)
        return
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
