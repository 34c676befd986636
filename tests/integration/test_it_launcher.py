"""``hybrid-testbed`` process behaviour: Ctrl-C (SIGINT) and SIGTERM clean up every child and exit 130 / 143 saying
so; a child that fails at start makes the launcher exit nonzero with its message; a bad config exits 2; a free-running
run reports real time and a predicted row equal to the plant's trajectory."""

from __future__ import annotations

import fcntl
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_harness import run_node, wait_for_stderr

EXE = str(Path(sys.executable).with_name("hybrid-testbed"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _children(pid: int) -> list[int]:
    """Direct child processes of ``pid`` (Linux ``/proc/<pid>/task/<tid>/children``)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


@pytest.mark.parallel  # may run beside another test (pytest.ini): a lock-step run interrupted, exit codes
@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_interrupt_stops_children_and_exits_128_plus_signal(tmp_path, ros_env, lab_active_design, sig):
    proc = subprocess.Popen([EXE, "lab-5story-si", "--design", str(lab_active_design), "--duration", "30",
                             "--sample-rate", "200", "--out", str(tmp_path / "run")], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    pids: list[int] = []
    try:
        text, m = wait_for_stderr(proc, r"running \d+ samples", 60.0)
        assert m, text
        pids = _children(proc.pid)  # the launcher's child processes, from the kernel (not from its log)
        assert len(pids) >= 2, text
        time.sleep(1.0)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + sig, err
    assert f"run interrupted by {sig.name}; no summary" in err and f"exit {128 + sig}" in err, err
    assert out == "", out  # no table from an interrupted run
    deadline = time.monotonic() + 5.0
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids), "children left running"


@pytest.mark.parallel  # may run beside another test (pytest.ini): a refused configure, no real-time loop
@pytest.mark.timeout(90)
def test_failing_child_gives_nonzero_exit(tmp_path, ros_env, lab_active_design):
    # at 2 Hz the sampled closed loop of this design is unstable: the controller refuses to configure (the
    # lifecycle transition fails with the node's reason in its log), and the launcher exits 1
    r = run_node(EXE, ros_env, args=["lab-5story-si", "--design", str(lab_active_design), "--sample-rate", "2",
                                     "--duration", "1"], timeout=80)
    assert r.returncode == 1, r.stderr
    assert "/active_controller: transition 'configure' failed" in r.stderr, r.stderr
    assert "configure failed" in r.stderr and "unstable" in r.stderr, r.stderr


@pytest.mark.timeout(90)
def test_the_launcher_cleans_zombie_shared_memory_before_its_nodes_start(tmp_path, ros_env, lab_active_design):
    """Not beside another test (its clean-up would race with a participant starting there): a Fast DDS segment
    whose lock file nobody holds (a killed process's) is gone after a launch, a locked (live) one is kept; the suite's
    own setting (``HYBRID_SHM_CLEAN=0``) keeps both."""
    shm = Path("/dev/shm")
    assert (Path(sys.prefix) / "tools" / "fastdds" / "shm" / "clean.py").is_file(), "Fast DDS's shm clean tool"
    zombie, live = (shm / f"fastrtps_{secrets.token_hex(8)}" for _ in range(2))
    fd = -1
    try:
        for seg in (zombie, live):
            seg.write_bytes(b"\0" * 16)
            Path(f"{seg}_el").write_bytes(b"")
        fd = os.open(f"{live}_el", os.O_RDWR)
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # what a live Fast DDS process holds
        args = ["lab-5story-si", "--design", str(lab_active_design), "--sample-rate", "2", "--duration", "1"]
        r = run_node(EXE, ros_env, args=args, timeout=80)  # the suite's environment: HYBRID_SHM_CLEAN=0
        assert r.returncode == 1 and zombie.exists() and live.exists(), r.stderr
        r = run_node(EXE, {**ros_env, "HYBRID_SHM_CLEAN": "1"}, args=args, timeout=80)
        assert r.returncode == 1, r.stderr  # the controller refuses 2 Hz (test_failing_child_gives_nonzero_exit)
        assert not zombie.exists() and not Path(f"{zombie}_el").exists(), "the zombie segment was not removed"
        assert live.exists() and Path(f"{live}_el").exists(), "a live (locked) segment was removed"
    finally:
        if fd >= 0:
            os.close(fd)
        for f in (live, Path(f"{live}_el"), zombie, Path(f"{zombie}_el")):
            f.unlink(missing_ok=True)


@pytest.mark.parallel  # may run beside another test (pytest.ini): exit codes, no run
@pytest.mark.timeout(120)
def test_bad_config_exits_2(tmp_path, ros_env):
    r = run_node(EXE, ros_env, args=["lab-5story-si", "--sample-rate", "-5"], timeout=35)
    assert r.returncode == 2 and "--sample-rate" in r.stderr, r.stderr
    r = run_node(EXE, ros_env, args=["lab-5story-si", "--ground-motion", "no_such_quake"], timeout=35)
    assert r.returncode == 2 and "no_such_quake" in r.stderr, r.stderr
    r = run_node(EXE, ros_env, args=[str(tmp_path / "missing.yaml")], timeout=35)
    assert r.returncode == 2 and "does not exist" in r.stderr, r.stderr


@pytest.mark.timeout(150)
def test_free_running_run_reports_realtime_from_the_plant_and_controller(free_running_run):
    """On the free-running run shared with test_it_composition (conftest ``free_running_run``: 200 Hz, 2 s)."""
    from free_running import FreeRunningRuns
    from hybrid_common.contract import REALTIME_KEYS

    n = 401  # 200 Hz x 2 s + 1
    assert (FreeRunningRuns.RATE, FreeRunningRuns.DURATION) == (200.0, 2.0)
    r, _out = free_running_run
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    run = summary["run"]
    # the predicted row: the design model driven by the record's a_g and applied forces is the sim's own trajectory
    nrmse = summary["prediction_nrmse"]
    assert len(nrmse) == 5 and max(nrmse) < 1e-9, nrmse
    rows = summary["rows"]
    assert rows["predicted"]["peak_drift"] == pytest.approx(rows["hybrid"]["peak_drift"], rel=1e-9)
    assert rows["predicted"]["peak_force"] == rows["hybrid"]["peak_force"] > 0
    # the table comes from the plant's full-rate record: complete in free-running mode too
    # nothing missing (behind the bridge the control PC's record also counts rows without a response value)
    assert run["complete"] and run["recorded_samples"] == n and run["missing"]["samples"] == 0, run
    assert set(run["missing"]) >= {"samples", "non_finite"} and not any(run["missing"].values()), run["missing"]
    rt = run["realtime"]
    assert set(REALTIME_KEYS) | {"controller_latency_us", "controller_cpu_percent"} == set(rt), rt
    assert rt["samples"] == n and rt["commands_on_time"] + rt["commands_late"] + rt["commands_missing"] == n, rt
    assert rt["on_time_fraction"] == pytest.approx(rt["commands_on_time"] / n)
    lat = rt["controller_latency_us"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"] and rt["controller_cpu_percent"] > 0, rt
    aff = run["cpu_affinity"]
    assert aff["enabled"] == (len(os.sched_getaffinity(0)) >= 2) and not aff["errors"], aff


@pytest.mark.timeout(200)
def test_manual_arm_waits_in_shadow_for_the_operators_service_call(tmp_path, ros_env, lab_active_design):
    """``--arm manual``: the run streams with zero force until the launcher's ``~/arm`` Trigger is called (here by
    this test as the operator), then arms: the first armed command's sample is where the applied force starts."""
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    out = tmp_path / "run"
    proc = subprocess.Popen([EXE, "lab-5story-si", "--design", str(lab_active_design), "--sample-rate", "200",
                             "--duration", "6", "--no-lockstep", "--arm", "manual", "--json", "--out", str(out)],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = Node("operator", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        text, m = wait_for_stderr(proc, r"waiting for the operator to arm", 120.0)
        assert m, text
        time.sleep(1.0)  # the run streams in shadow meanwhile
        cli = node.create_client(Trigger, "/hybrid_testbed_recorder/arm")
        assert cli.wait_for_service(timeout_sec=20.0)
        fut = cli.call_async(Trigger.Request())
        ex.spin_until_future_complete(fut, timeout_sec=20.0)
        assert fut.result() is not None and fut.result().success
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, text + stderr
    summary = json.loads(stdout)
    k = summary["armed_at_sample"]
    assert summary["arm"] == "manual" and k is not None and 0 < k < summary["samples"], summary
    force = np.load(out / "hybrid_run.npz")["story_forces"]
    assert np.all(force[:k] == 0.0)  # shadow: nothing applied before the first armed command
    assert np.abs(force[k:]).max() > 0.0
