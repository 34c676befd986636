"""The one spin loop every node of the suite uses (SingleThreadedExecutor, signal-safe).

rclpy's signal handler shuts the context down on SIGINT/SIGTERM; when that happens while ``spin_once`` is
waiting, rclpy raises (``ExternalShutdownException``, ``KeyboardInterrupt``, or an ``RCLError`` from the wait
set).  All of them mean "exit normally" once the context is no longer ok.
"""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import Executor, ExternalShutdownException


def spin_until_shutdown(executor: Executor, done: Callable[[], bool] | None = None,
                        timeout_sec: float = 0.1) -> None:
    """``spin_once`` until rclpy shuts down (SIGINT/SIGTERM) or ``done()`` is true; never raises for a signal."""
    try:
        while rclpy.ok() and not (done is not None and done()):
            executor.spin_once(timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # a signal that shut the context down between ok() and the wait set
        if rclpy.ok():
            raise
