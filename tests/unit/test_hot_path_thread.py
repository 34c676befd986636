"""The hot-path thread's mark (its operating-system name, read back from /proc) and the priority the launcher gives
it (one step above the other threads of its process, at most 99); without a marked thread, the main thread."""

from __future__ import annotations

import os
import sys
import threading

import pytest
from hybrid_common.hot_path_thread import HOT_PATH_SWITCH_INTERVAL_S, HOT_PATH_THREAD_NAME, mark_hot_path_thread
from hybrid_testbed.affinity import hot_path_tid, thread_priority

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="thread names in /proc: Linux only")


def test_the_marked_thread_is_found_by_its_name_and_gets_one_step_more() -> None:
    before = sys.getswitchinterval()
    out: dict[str, object] = {}
    go_on = threading.Event()

    def hot() -> None:
        out["why"] = mark_hot_path_thread()
        out["tid"] = threading.get_native_id()
        with open(f"/proc/self/task/{out['tid']}/comm") as f:
            out["comm"] = f.read().strip()
        go_on.wait(10)

    t = threading.Thread(target=hot, name="python_name_is_not_it")
    t.start()
    try:
        while "comm" not in out:
            t.join(0.01)
        assert out["why"] == "" and out["comm"] == HOT_PATH_THREAD_NAME
        tid, main = int(out["tid"]), threading.get_native_id()  # type: ignore[call-overload]
        assert hot_path_tid(os.getpid()) == tid  # found by its name
        assert thread_priority(tid, tid, 50) == 51 and thread_priority(tid, tid, 99) == 99
        assert thread_priority(main, tid, 50) == 50  # every other thread at the run's priority
        assert sys.getswitchinterval() == pytest.approx(HOT_PATH_SWITCH_INTERVAL_S)
    finally:
        go_on.set()
        t.join()
        sys.setswitchinterval(before)


def test_without_a_marked_thread_the_main_thread_is_the_hot_path() -> None:
    import subprocess

    child = subprocess.Popen([sys.executable, "-c", "import threading, time; threading.Thread(target=time.sleep, "
                              "args=(5,), daemon=True).start(); time.sleep(5)"])
    try:
        for _ in range(100):  # both threads up
            if len(os.listdir(f"/proc/{child.pid}/task")) >= 2:
                break
            threading.Event().wait(0.02)
        assert len(os.listdir(f"/proc/{child.pid}/task")) >= 2
        assert hot_path_tid(child.pid) == child.pid
    finally:
        child.kill()
        child.wait()
