"""Bridge-only tests: faulty datagrams (lost, duplicated, reordered, corrupt) are counted and never reach ROS as
data; loopback-only defaults; exit code 0 on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from plant_harness import BIN, Observer, Plant, Run, ros_env, stamp_s
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import simulate


@pytest.mark.timeout(60)
def test_faulty_datagrams_counted_and_never_published(tmp_path: Path, domain: int, observer: Observer) -> None:
    plant = Plant("bridge", tmp_path, domain)
    rate, duration = 200.0, 2.0
    faults = {"drop": 0.05, "duplicate": 0.05, "reorder": 0.05, "corrupt": 0.08, "fault-seed": 11}
    run = Run(rate=rate, ground="sine", duration=duration, sine_amplitude=1.0, sine_frequency=2.0, exit_on_end=True,
              clock="sim", daq_faults=faults)
    try:
        plant.start(run, start_source=False)
        assert observer.wait_matched(20.0), plant.output()
        plant.start_daq()  # starts its record on the bridge's first keep-alive frame
        daq = plant.procs["fake_daq"].p
        assert observer.spin_until(lambda: daq.poll() is not None, 30.0), plant.output()
        observer.spin_for(0.3)
    finally:
        rc = plant.close()
    assert all(v == 0 for v in rc.values()), (rc, plant.output())
    st = plant.daq_stats()
    n = int(round(duration * rate)) + 1
    assert st["samples"] == n
    f = {k: set(v) for k, v in st["faults"].items()}
    assert all(len(v) > 3 for v in f.values()), st["fault_counts"]  # every kind was injected
    # only intact, new frames reach ROS: each once, in order, with its own DAQ time stamp (the bridge published
    # exactly the expected set, see the counters below; the observer may miss a few under CPU load: keep-last 10)
    ks = [round(stamp_s(m) * rate) for _, m in observer.sensors]
    expected = sorted(set(range(n)) - f["dropped"] - f["corrupted"] - f["reordered"])
    assert all(b > a for a, b in zip(ks, ks[1:])), "duplicate or out-of-order sample published"
    assert not set(ks) - set(expected), sorted(set(ks) - set(expected))
    assert len(ks) >= 0.95 * len(expected), (len(ks), len(expected))
    for topic in (observer.ground, observer.response):
        kt = [round(stamp_s(m) * rate) for m in topic]
        assert all(b > a for a, b in zip(kt, kt[1:])) and not set(kt) - set(expected)
    # ... carrying the right values after the channel map's scale and offset (no force: open loop)
    _, a_k = make_ground_motion("sine", dt=1.0 / rate, duration=duration, sine_amplitude=1.0, sine_frequency=2.0)
    X, ACC = simulate(plant.model, a_k, 1.0 / rate)
    np.testing.assert_allclose([m.position for _, m in observer.sensors], X[ks], rtol=1e-9, atol=1e-12)
    kg = [round(stamp_s(g) * rate) for g in observer.ground]
    np.testing.assert_allclose([g.accel.linear.x for g in observer.ground], a_k[kg], rtol=1e-9, atol=1e-12)
    kr = [round(stamp_s(r) * rate) for r in observer.response]
    np.testing.assert_allclose([r.effort for r in observer.response], ACC[kr], rtol=1e-9, atol=1e-9)
    # the bridge counted every fault
    c = plant.bridge_summary()["sensor_frames"]
    assert c["corrupt"] == len(f["corrupted"])
    assert c["duplicated"] == len(f["duplicated"])
    assert c["reordered"] == len(f["reordered"])
    assert c["lost"] == len(f["dropped"]) + len(f["corrupted"])  # never received intact
    assert c["accepted"] == len(expected) == plant.bridge_summary()["published"]
    assert c["received"] == st["sent"]
    assert "DAQ datagrams not used" in plant.output()


def _run(args: list[str], tmp: Path, domain: int, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run(args, env=ros_env(tmp, domain), capture_output=True, text=True, timeout=timeout)


@pytest.mark.timeout(60)
def test_loopback_only_defaults_and_sigterm(tmp_path: Path, domain: int) -> None:
    r = _run([str(BIN / "testbed-bridge"), "--ros-args", "-p", "daq_host:=192.168.1.10"], tmp_path, domain)
    assert r.returncode == 2 and "not a loopback address" in r.stderr, (r.returncode, r.stdout, r.stderr)
    r = _run([str(BIN / "fake-daq"), "--bridge-host", "10.0.0.1"], tmp_path, domain)
    assert r.returncode == 2 and "loopback" in r.stderr, r.stderr
    r = _run([str(BIN / "fake-daq"), "--drop", "1.5"], tmp_path, domain)
    assert r.returncode == 2
    plant = Plant("bridge", tmp_path, domain)
    plant.start(Run(rate=100.0))
    obs = Observer(domain)
    try:
        assert obs.wait_matched(20.0), plant.output()
        assert obs.spin_until(lambda: len(obs.sensors) > 20, 10.0)
    finally:
        obs.close()
        rc_daq = plant.procs["fake_daq"].stop(signal.SIGTERM)
        rc_bridge = plant.procs["testbed_bridge"].stop(signal.SIGTERM)
    assert rc_daq == 0 and rc_bridge == 0, plant.output()
    assert "fake_daq summary" in plant.output() and "testbed_bridge summary" in plant.output()
