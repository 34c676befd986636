"""The thread that answers the samples, told apart from the rest of its process (ROS-free).

A control host runs several threads: the one that answers the samples (the bridge's DAQ reader, the composed
sim's sample clock), the executor's (timers, services, status publications) and the middleware's.  The launcher
gives all of them ``SCHED_FIFO`` on the controller's core (:mod:`hybrid_testbed.affinity`).  At one priority a
real-time thread is never preempted by another of the same priority: a frame that arrives while the executor's
thread publishes a status waits for it to finish, and then for the interpreter lock.  So:

* :func:`mark_hot_path_thread` names the calling thread ``HOT_PATH_THREAD_NAME`` in the operating system (Linux
  ``prctl(PR_SET_NAME)``; the name shows in ``/proc/PID/task/TID/comm``, ``top -H``, ``ps -L``), where the
  launcher finds it and gives it one priority step above the process's other threads: a frame's arrival preempts
  whatever else runs on that core;
* and shortens the interpreter's switch interval to at most :data:`HOT_PATH_SWITCH_INTERVAL_S`
  (``sys.setswitchinterval``; CPython's default is 5 ms): a thread that waits for the interpreter lock asks its
  holder to hand it over after that long, so the hot path waits at most about that, plus the C call the holder is
  in, instead of a whole callback of another thread.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: The operating-system name of the hot-path thread (Linux keeps 15 bytes).
HOT_PATH_THREAD_NAME = "hybrid_hot_path"
#: The interpreter switch interval (s) of a process with a hot-path thread.
HOT_PATH_SWITCH_INTERVAL_S = 1e-4
_PR_SET_NAME = 15


def mark_hot_path_thread() -> str:
    """Name the calling thread :data:`HOT_PATH_THREAD_NAME` and shorten the process's switch interval to at most
    :data:`HOT_PATH_SWITCH_INTERVAL_S`; '' or why the name could not be set (not Linux, no ``prctl``)."""
    sys.setswitchinterval(min(sys.getswitchinterval(), HOT_PATH_SWITCH_INTERVAL_S))
    if not sys.platform.startswith("linux"):
        return f"thread names are not set on {sys.platform}"
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(_PR_SET_NAME, HOT_PATH_THREAD_NAME.encode(), 0, 0, 0) != 0:
            return f"prctl(PR_SET_NAME) failed: errno {ctypes.get_errno()}"
    except (OSError, AttributeError) as exc:
        return f"prctl is not available: {exc}"
    return ""


def thread_name(pid: int, tid: int) -> str:
    """The operating-system name of thread ``tid`` of process ``pid`` ('' if it cannot be read)."""
    try:
        with open(f"/proc/{pid}/task/{tid}/comm") as f:
            return f.read().strip()
    except OSError:
        return ""
