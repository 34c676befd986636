"""Expensive work of a parameter change (K validation, discretisation, limit derivation) beside the hot path.

A design push (new ``K``, ``p`` and ``design_id``) makes the controller rebuild the validation plant, validate and
discretise the new ``K`` (continuous and sampled closed loop), derive the plausibility limits and the sensor
checks (a Lyapunov equation) and, for a new ``p``, the actuators' capacity (a frequency sweep): 0.1-1 s of CPU.
None of it may stall the samples.

* :func:`prepare_switch` does the work for a :class:`SwitchJob` (pure, ROS-free; it only reads its inputs).
* :class:`Preparer` runs it in a worker process (``spawn``, started at configure, so its imports are done before
  the run; ``nice`` 19, so on a busy machine the hot path gets the CPU first): a thread would share the
  interpreter lock with the hot path and slow every sample down while it runs.
  While the worker is still starting, or should the process pool fail, the work runs in a thread instead.
* :func:`wait_beside_hot_path` waits for the result in the thread that answers the samples (rclpy answers a
  ``set_parameters`` request in the executor's thread, which also answers the sensor subscription of a controller
  in its own process): until the result is there it keeps taking the samples waiting on the sensor subscription and
  answering them with the running controller.  Composed with the plant (samples on the plant's thread) there is no
  subscription: the node does not wait at all (the push is answered "accepted, switching"; a timer on the executor
  picks the result up, :class:`PendingSwitch`).

The caller then swaps the prepared objects in between two samples, under its lock (reference swaps only).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from hybrid_common.evaluation_model import ActuatorSpec
from hybrid_common.model import BuildingModel
from hybrid_common.plant import Controller

from active_controller.core import PreparedController, prepare_controller
from active_controller.plausibility import story_force_capacity
from active_controller.supervision import Supervision, derive_supervision
from active_controller.validation import PlantContext, Validation

#: Longest wait (s) for the result between two looks at the sensor subscription.
POLL_S = 5e-5
#: ``nice`` increment of the worker process (the lowest priority).
WORKER_NICE = 19


@dataclass(frozen=True)
class SwitchJob:
    """What a parameter change needs prepared.  ``K`` None: the controller stays (only the supervision is derived
    again, for ``plant``, ``K_running`` at ``T``); ``p_new`` None: the plant stays ``plant``."""

    model: BuildingModel
    plant: PlantContext
    K_running: Controller
    K: Controller | None
    p_new: np.ndarray | None
    actuator: ActuatorSpec
    delay: float
    T: float
    method: str
    require_stable_controller: bool
    anti_windup: bool
    settings: Mapping[str, Any]
    max_story_force: np.ndarray


#: :func:`prepare_switch`'s answer: the prepared controller (or the refusing validation, or None: none asked for), the
#: supervision (None when refused) and the inverse actuator capacity at the new ``p`` (None: unchanged).
SwitchResult = tuple[PreparedController | Validation | None, Supervision | None, np.ndarray | None]


def prepare_switch(job: SwitchJob) -> SwitchResult:
    """The expensive part of a parameter change (see the module docstring).  Raises ``ValueError`` naming the
    parameter for a bad supervision setting."""
    if job.K is None:
        return None, derive_supervision(job.plant, job.K_running, job.T, job.settings), None
    plant = (PlantContext(job.model, job.p_new, job.actuator, job.delay) if job.p_new is not None else job.plant)
    ready = prepare_controller(job.K, job.T, job.method, plant, job.require_stable_controller, job.anti_windup)
    if isinstance(ready, Validation):
        return ready, None, None
    inv = None
    if job.p_new is not None:
        cap = story_force_capacity(job.model, job.p_new, job.max_story_force)
        inv = np.divide(1.0, cap, out=np.zeros_like(cap), where=cap > 0)
    return ready, derive_supervision(ready.plant, ready.K, ready.T, job.settings), inv


def _warm_up() -> bool:
    return True


#: ``prctl`` option (Linux): the signal a process gets when its parent ends
PR_SET_PDEATHSIG = 1


def _end_with_parent(parent_pid: int) -> None:
    """The worker ends (SIGTERM) when the node's process does, however that ends: a node killed with SIGKILL (a test
    timing out, the OOM killer) left its worker waiting for work forever.  Linux ``prctl``; elsewhere nothing."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent ended before the request was made
        os._exit(0)


def _lower_priority(parent_pid: int | None = None) -> None:
    """The worker's initializer: the lowest CPU priority (``nice`` 19), so on a busy machine the hot path's thread
    runs first and the preparation takes the idle time; Ctrl-C (SIGINT to the terminal's process group) is the
    node's to handle: the worker ends with the node's pool, or with the node's process (:func:`_end_with_parent`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        _end_with_parent(parent_pid)
    tasks = [int(t) for t in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") else [0]
    for tid in tasks:  # every thread (Linux: nice is per thread; the BLAS threads started with numpy's import)
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, tid, WORKER_NICE)


class Preparer:
    """Runs :func:`prepare_switch` in one worker process (see the module docstring)."""

    def __init__(self) -> None:
        self._pool: cf.ProcessPoolExecutor | None = None
        self._warm: cf.Future[bool] | None = None
        self.fallback_reason = ""
        try:
            self._pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                                initializer=_lower_priority, initargs=(os.getpid(),))
            self._warm = self._pool.submit(_warm_up)  # start the worker now: its imports take a second or more
        except (OSError, RuntimeError, ValueError) as exc:
            self.fallback_reason = f"no worker process ({exc}); preparing in a thread"

    def submit(self, job: SwitchJob) -> cf.Future[SwitchResult]:
        """The job's future (in the worker process; in a thread while it is still starting or when the process
        pool is not available: a push right at start must not wait seconds for the worker's imports)."""
        if self._pool is not None and self.state() == "ready":
            try:
                return self._pool.submit(prepare_switch, job)
            except (cf.BrokenExecutor, RuntimeError, OSError) as exc:
                self.fallback_reason = f"worker process failed ({exc}); preparing in a thread"
                self._pool = None
        fut: cf.Future[SwitchResult] = cf.Future()

        def run() -> None:
            try:
                fut.set_result(prepare_switch(job))
            except BaseException as exc:  # noqa: BLE001 - handed back to the caller
                fut.set_exception(exc)

        threading.Thread(target=run, name="controller-prepare", daemon=True).start()
        return fut

    def state(self) -> str:
        """``ready`` (the worker process is up), ``starting`` or ``thread`` (no worker process: the fallback)."""
        if self._pool is None:
            return "thread"
        return "ready" if self._warm is not None and self._warm.done() else "starting"

    def worker_pids(self) -> list[int]:
        """The worker process's pid (none before it started or after :meth:`shutdown`)."""
        procs = getattr(self._pool, "_processes", None) or {}
        return [int(pid) for pid in procs]

    def shutdown(self) -> None:
        """Stop the worker process at once: it holds nothing worth keeping (a preparation not done is abandoned).
        Asked only to end, a worker at ``nice`` 19 on a busy machine takes seconds to get the CPU for it, and the
        node's interpreter waits for it at exit (``concurrent.futures`` joins its pool then)."""
        if self._pool is None:
            return
        procs = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                proc.terminate()
        for proc in procs:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                proc.join(timeout=2.0)
        self._pool = None


def take_and_answer(subscription: Any) -> bool:
    """Take one waiting message from an rclpy ``subscription`` and hand it to its callback; False if none waits."""
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    if taken is None:
        return False
    subscription.callback(taken[0])
    return True


def wait_beside_hot_path(future: cf.Future[SwitchResult], subscription: Any | None) -> SwitchResult:
    """``future``'s result (or its exception), while the samples on ``subscription`` keep being answered (see the
    module docstring; ``subscription`` None: just wait).  A worker process that died is a ``RuntimeError``."""
    if subscription is not None:
        while not future.done():
            if not take_and_answer(subscription):
                cf.wait([future], timeout=POLL_S)
    return switch_result(future)


def switch_result(future: cf.Future[SwitchResult]) -> SwitchResult:
    """The result of a done ``future`` (its exception raised; a worker process that died is a ``RuntimeError``)."""
    try:
        return future.result()
    except cf.BrokenExecutor as exc:
        raise RuntimeError(f"the preparing worker process failed: {exc}") from exc


#: :attr:`PendingSwitch` states reported on ``controller/status`` (key ``switch``): none pushed yet, being prepared
#: (composed: the push was answered "accepted, switching"), installed (running), refused (the old one kept).
SWITCH_STATES = ("none", "preparing", "switched", "refused")


@dataclass
class PendingSwitch:
    """A parameter change whose preparation runs (the ``future``): what to install once it is ready (the checked
    ``changes``, the supervision ``settings``, the new rate (Hz), stale timeout (s) and its setting, the rebuilt
    passive ``emulator``) and, composed (answered before the preparation is done), the ``previous`` parameter values
    to restore if it is refused; ``t_submit`` (``time.monotonic``, s) and ``samples_at_submit`` (the node's sample
    count then): how long it took and how many samples were answered meanwhile."""

    future: cf.Future[SwitchResult]
    changes: dict[str, Any]
    settings: dict[str, Any]
    rate: float
    stale: float
    stale_setting: float
    emulator: Any
    design_id: str
    previous: list[Any]
    t_submit: float = 0.0
    samples_at_submit: int = 0
