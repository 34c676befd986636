"""Expensive work of a parameter change (K validation, discretisation, limit derivation) beside the hot path.

rclpy answers a ``set_parameters`` request synchronously in the executor's thread, the thread that also answers the
sensor samples of a controller in its own process.  :func:`run_beside_hot_path` runs the work on a worker thread
and, until it is done, keeps taking the samples waiting on the sensor subscription and answering them with the
running controller (the work only reads it); the caller then swaps the prepared objects in between two samples.
While the worker runs the interpreter's thread switch interval is lowered to ``SWITCH_INTERVAL_S`` so a sample
waits at most about that long for the interpreter.  Composed with the plant (the samples arrive on the plant's
thread) there is no subscription: the work runs in the calling thread, outside the plant's lock.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")

#: Thread switch interval (s) while the worker runs.
SWITCH_INTERVAL_S = 1e-4
#: Longest wait (s) for the worker between two looks at the subscription.
POLL_S = 5e-5


def take_and_answer(subscription: Any) -> bool:
    """Take one waiting message from an rclpy ``subscription`` and hand it to its callback; False if none waits."""
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    if taken is None:
        return False
    subscription.callback(taken[0])
    return True


def run_beside_hot_path(work: Callable[[], T], subscription: Any | None) -> T:
    """``work()``'s result (or its exception), computed while the samples on ``subscription`` keep being answered
    (see the module docstring; ``subscription`` None: computed in this thread)."""
    if subscription is None:
        return work()
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = work()
        except BaseException as exc:  # noqa: BLE001 - handed back to the caller
            box["error"] = exc

    worker = threading.Thread(target=run, name="controller-prepare", daemon=True)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(min(interval, SWITCH_INTERVAL_S))
    try:
        worker.start()
        while worker.is_alive():
            if not take_and_answer(subscription):
                worker.join(POLL_S)
    finally:
        sys.setswitchinterval(interval)
    if "error" in box:
        raise box["error"]
    return box["value"]
