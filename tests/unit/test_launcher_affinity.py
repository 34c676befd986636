"""hybrid_testbed.affinity: the plan (on by default with >= 2 cores) and pinning every thread of a child process."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hybrid_testbed import affinity


def test_plan_default_on_with_two_cores_and_off_with_one():
    p = affinity.plan_affinity(None, [0, 1])
    assert p.enabled and p.plant == [0] and p.controller == [1]
    assert p.to_dict() == {"requested": True, "enabled": True, "plant_cores": [0], "controller_cores": [1],
                           "reason": None, "errors": [], "realtime_priority": 0, "realtime_applied": False,
                           "realtime_errors": [], "cpu_latency": None}
    one = affinity.plan_affinity(None, [3])
    assert not one.requested and not one.enabled and "1 core" in one.reason
    forced = affinity.plan_affinity(True, [3])
    assert forced.requested and not forced.enabled and "at least 2 cores" in forced.reason
    off = affinity.plan_affinity(False, [0, 1, 2, 3])
    assert not off.requested and not off.enabled and "--no-cpu-affinity" in off.reason


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2, reason="needs 2 cores")
def test_pin_moves_every_thread_of_a_child():
    code = ("import threading, time\n"
            "for _ in range(3): threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
            "print('ready', flush=True); time.sleep(30)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        core = sorted(os.sched_getaffinity(0))[1]
        plan = affinity.plan_affinity(True)
        plan.plant, plan.controller = [core], [core]
        affinity.apply(plan, [proc.pid], [])
        assert not plan.errors, plan.errors
        tids = os.listdir(f"/proc/{proc.pid}/task")
        assert len(tids) >= 4
        for tid in tids:  # independent check: the kernel's view of each thread
            line = next(ln for ln in open(f"/proc/{proc.pid}/task/{tid}/status") if ln.startswith("Cpus_allowed_list"))
            assert line.split(":")[1].strip() == str(core), (tid, line)
    finally:
        proc.kill()
        proc.wait(timeout=5)


@pytest.mark.skipif(not hasattr(os, "SCHED_FIFO"), reason="no SCHED_FIFO")
def test_realtime_priority_every_thread_or_reported():
    code = ("import threading, time\n"
            "for _ in range(2): threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
            "print('ready', flush=True); time.sleep(30)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        plan = affinity.plan_affinity(False)
        plan.realtime_priority = 1
        affinity.apply(plan, [proc.pid], [])  # not yet: real time is applied only once the graph is ready
        assert os.sched_getscheduler(proc.pid) == os.SCHED_OTHER
        affinity.apply(plan, [proc.pid], [], realtime=True)
        report = plan.to_dict()
        if plan.realtime_errors:  # the OS does not permit it: reported, the run goes on
            assert not report["realtime_applied"] and report["realtime_errors"]
            return
        assert report["realtime_applied"]
        for tid in os.listdir(f"/proc/{proc.pid}/task"):  # independent check: the kernel's policy of each thread
            assert os.sched_getscheduler(int(tid)) == os.SCHED_FIFO, tid
            # the hot path one step higher: here (no thread named hybrid_hot_path) the main thread
            assert os.sched_getparam(int(tid)).sched_priority == (2 if int(tid) == proc.pid else 1), tid
    finally:
        proc.kill()
        proc.wait(timeout=5)


def test_cpu_latency_request_writes_the_value_holds_it_and_reports_failures(tmp_path):
    import struct

    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    req = affinity.CpuLatencyRequest(0, device=str(dev))
    assert req.open() and req.held and req.to_dict() == {"device": str(dev), "latency_us": 0, "applied": True,
                                                         "error": None}
    assert struct.unpack("i", dev.read_bytes()) == (0,)  # the PM QoS request format: one native int32
    req.close()
    assert not req.held and not req.to_dict()["applied"]
    missing = affinity.CpuLatencyRequest(0, device=str(tmp_path / "absent"))
    assert not missing.open() and not missing.held
    assert missing.to_dict()["error"].startswith(str(tmp_path / "absent")), missing.to_dict()
