"""Plant-side conformance suite (docs/topic_contract.md): every test runs against the simulator node and against
the testbed bridge + fake DAQ; any plant-side node must pass all of them."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hybrid_common.actuation import incidence_matrix
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.plant import Controller
from plant_harness import (
    BIN,
    FORCE_LIMIT,
    Observer,
    Plant,
    Run,
    command,
    ros_env,
    stamp_s,
    static_deflection,
    without_start_repeats,
)
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from structure_sim.ground_motion import make_ground_motion
from structure_sim.simulation import StructureSimulator, simulate

PLANT_PUBLISHES = {
    "/structure/sensors": "sensor_msgs/msg/JointState",
    "/structure/ground_acceleration": "geometry_msgs/msg/AccelStamped",
    "/structure/response": "sensor_msgs/msg/JointState",
}


def _start(plant: Plant, obs: Observer, run: Run) -> None:
    plant.start(run)
    assert obs.wait_matched(20.0), f"plant topics never matched\n{plant.output()}"


def _mean_positions(obs: Observer, since: float) -> tuple[np.ndarray, np.ndarray, int]:
    rows = [m for t, m in obs.sensors if t >= since]
    pos = np.array([m.position for m in rows])
    return pos[:, :3].mean(axis=0), np.abs(pos[:, 3:]).max(axis=0), len(rows)


@pytest.mark.timeout(60)
def test_topics_types_qos_names_and_rate(plant: Plant, observer: Observer) -> None:
    _start(plant, observer, Run(rate=200.0))
    assert observer.spin_until(lambda: len(observer.sensors) >= 100, 20.0), plant.output()
    t_first = time.monotonic()
    observer.spin_for(1.5)
    elapsed = time.monotonic() - t_first
    model = plant.model
    node = observer.node
    for topic, typ in PLANT_PUBLISHES.items():
        infos = [i for i in node.get_publishers_info_by_topic(topic) if i.node_name != node.get_name()]
        assert infos, f"{topic}: no plant publisher"
        for i in infos:
            assert i.topic_type == typ, (topic, i.topic_type)
            assert i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
            assert i.qos_profile.durability == DurabilityPolicy.VOLATILE
    subs = [i for i in node.get_subscriptions_info_by_topic("/actuators/command") if i.node_name != node.get_name()]
    assert subs and all(i.topic_type == "sensor_msgs/msg/JointState" for i in subs)
    assert all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in subs)
    assert node.count_publishers("/clock") == 0  # wall-clock mode
    # contents
    msg = observer.sensors[-1][1]
    assert list(msg.name) == model.sensor_names and msg.header.frame_id == "ground"
    assert len(msg.position) == len(model.sensors) and not msg.velocity and not msg.effort
    r = observer.response[-1]
    assert list(r.name) == ["floor_1", "floor_2", "floor_3"] and r.header.frame_id == "ground"
    assert len(r.position) == len(r.velocity) == len(r.effort) == 3
    g_stamps = {stamp_s(g) for g in observer.ground}
    s_stamps = [stamp_s(m) for _, m in observer.sensors]
    assert sum(s in g_stamps for s in s_stamps[-100:]) >= 95  # ground sample shares the sensor stamp
    # rate: by arrival and by stamps (wall clock), 200 Hz
    rate = sum(t >= t_first for t, _ in observer.sensors) / elapsed
    assert 150 < rate < 250, rate
    assert abs(np.median(np.diff(s_stamps[100:])) - 0.005) < 1.5e-3
    assert abs(time.time() - s_stamps[-1]) < 5.0  # wall-clock stamps


@pytest.mark.timeout(60)
def test_static_deflection_units_signs_and_force_limit(plant: Plant, observer: Observer) -> None:
    names = [a.name for a in plant.model.actuators]
    s = np.array([800.0, -400.0, 200.0])
    observer.responder = lambda _m: command(names, s.tolist())
    _start(plant, observer, Run(rate=200.0))
    assert observer.spin_until(lambda: len(observer.sensors) > 10, 20.0), plant.output()
    observer.spin_for(0.9)
    t0 = time.monotonic()
    observer.spin_for(0.3)
    q, v, n = _mean_positions(observer, t0)
    assert n > 30, n
    np.testing.assert_allclose(q, static_deflection(s), rtol=2e-3, atol=1e-7)  # q_i = sum s_j / k_j  (m, N)
    assert np.all(v < 1e-4), v
    rq = np.array([m.position for m in observer.response[-20:]]).mean(axis=0)
    np.testing.assert_allclose(rq, static_deflection(s), rtol=2e-3, atol=1e-7)
    # beyond the limit: clipped to +-force_limit
    s_big = np.array([3.0 * FORCE_LIMIT, 0.0, -5.0 * FORCE_LIMIT])
    observer.responder = lambda _m: command(names, s_big.tolist())
    observer.spin_for(0.9)
    t0 = time.monotonic()
    observer.spin_for(0.3)
    q, _, _ = _mean_positions(observer, t0)
    np.testing.assert_allclose(q, static_deflection(np.clip(s_big, -FORCE_LIMIT, FORCE_LIMIT)), rtol=2e-3, atol=1e-7)
    assert plant.alive(), plant.output()
    rc = plant.close()
    assert all(v == 0 for v in rc.values()), (rc, plant.output())
    if plant.kind == "bridge":
        c = plant.bridge_summary()["commands"]
        assert c["clipped"] > 20 and c["malformed"] == 0 and c["accepted"] > 100, c


MALFORMED = [
    (["story_1.brace", "story_2.brace"], [1.0, 2.0]),  # too few
    (["story_1.brace", "story_2.brace", "story_9.brace"], [1.0, 2.0, 3.0]),  # unknown name
    (["story_1.brace", "story_1.brace", "story_3.brace"], [1.0, 2.0, 3.0]),  # duplicate
    (["story_1.brace", "story_2.brace", "story_3.brace"], [1.0, float("nan"), 3.0]),  # NaN
    (["story_1.brace", "story_2.brace", "story_3.brace"], [1.0, 2.0]),  # effort length
    ([], []),
]


@pytest.mark.timeout(60)
def test_malformed_commands_zero_force_counted_never_crash(plant: Plant, observer: Observer) -> None:
    names = [a.name for a in plant.model.actuators]
    s = np.array([800.0, 400.0, -200.0])
    observer.responder = lambda _m: command(names, s.tolist())
    _start(plant, observer, Run(rate=200.0))
    assert observer.spin_until(lambda: len(observer.sensors) > 10, 20.0), plant.output()
    observer.spin_for(0.9)
    t0 = time.monotonic()
    observer.spin_for(0.2)
    q, _, _ = _mean_positions(observer, t0)
    np.testing.assert_allclose(q, static_deflection(s), rtol=2e-3, atol=1e-7)
    count = {"n": 0}

    def bad(_m):
        n, e = MALFORMED[count["n"] % len(MALFORMED)]
        count["n"] += 1
        return command(n, e)

    observer.responder = bad
    observer.spin_for(0.9)
    t0 = time.monotonic()
    observer.spin_for(0.2)
    q, _, n = _mean_positions(observer, t0)
    assert n > 20  # still publishing at rate
    np.testing.assert_allclose(q, 0.0, atol=2e-3 * np.abs(static_deflection(s)).max())  # zero force applied
    observer.responder = None
    assert plant.alive(), plant.output()
    rc = plant.close()
    assert all(v == 0 for v in rc.values()), (rc, plant.output())
    assert "/actuators/command ignored" in plant.output()
    if plant.kind == "bridge":
        c = plant.bridge_summary()["commands"]
        assert 0.9 * count["n"] <= c["malformed"] <= count["n"], (c, count)


def _zero_design(plant: Plant, path: Path) -> Path:
    m = plant.model
    ny, nu = len(m.sensors), len(m.control_floors)
    K = Controller(np.array([[-1.0]]), np.zeros((1, ny)), np.zeros((nu, 1)), np.zeros((nu, ny)))
    save_design(path, {"model": m.name, "mode": "active", "gamma1": 1.0, "design_id": "conformance-zero",
                       "p": {}, "controller": controller_to_dict(K, m.sensor_names, m.input_names)}, m)
    return path


@pytest.mark.timeout(60)
def test_stale_source_no_more_samples_and_controller_goes_safe(plant: Plant, observer: Observer,
                                                                tmp_path: Path, domain: int) -> None:
    design = _zero_design(plant, tmp_path / "design.yaml")
    log = open(tmp_path / "controller.log", "w")  # noqa: SIM115
    ctrl = subprocess.Popen([str(BIN / "active-controller"), "--ros-args", "-p", f"design_file:={design}",
                             "-p", "sample_rate:=200.0"], env=ros_env(tmp_path, domain), stdout=log,
                            stderr=subprocess.STDOUT)
    try:
        _start(plant, observer, Run(rate=200.0))
        assert observer.spin_until(lambda: observer.status_values().get("state") == "running", 20.0), \
            (observer.status_values(), plant.output(), (tmp_path / "controller.log").read_text())
        plant.stop_source()
        observer.spin_for(0.3)
        n_stop = len(observer.sensors)
        assert observer.spin_until(lambda: observer.status_values().get("state") == "safe_hold", 5.0), \
            observer.status_values()
        assert "stale" in observer.status_values().get("hold_reason", "")
        observer.spin_for(0.3)
        assert len(observer.sensors) == n_stop  # nothing published while the source is silent
        plant.resume_source()
        assert observer.spin_until(lambda: len(observer.sensors) > n_stop + 20, 10.0), plant.output()
        assert plant.alive(), plant.output()
    finally:
        ctrl.send_signal(2)
        try:
            ctrl.wait(timeout=10)
        except subprocess.TimeoutExpired:
            ctrl.kill()
            ctrl.wait()
        log.close()
    rc = plant.close()
    assert all(v == 0 for v in rc.values()), (rc, plant.output())
    if plant.kind == "bridge":
        assert "DAQ stale" in plant.output() and "publishing resumed" in plant.output()
        assert plant.bridge_summary()["stale"] >= 1


@pytest.mark.parallel  # may run beside another test (pytest.ini): lock-step (2 s timeout), exact loop
@pytest.mark.timeout(90)
def test_lockstep_closed_loop_equals_sampled_model(plant: Plant, observer: Observer) -> None:
    """Lock-step: controller <-> plant gives exactly the sampled closed loop (here a constant story force)."""
    model = plant.model
    names = [a.name for a in model.actuators]
    s = np.array([300.0, -150.0, 60.0])
    observer.responder = lambda _m: command(names, s.tolist())
    rate, duration = 100.0, 0.5
    run = Run(rate=rate, ground="sine", duration=duration, sine_amplitude=2.0, sine_frequency=3.0, lockstep=True,
              exit_on_end=True, clock="sim")
    _start(plant, observer, run)
    n = int(round(duration * rate)) + 1
    ok = observer.spin_until(lambda: len(observer.response) >= n and len(without_start_repeats(observer.sensors)) >= n,
                             40.0)
    observer.spin_for(0.2)
    assert ok, (len(observer.sensors), len(observer.response), plant.output())
    sens = without_start_repeats(observer.sensors)[:n]  # the start handshake may repeat sample 0 until answered
    resp = observer.response[:n]
    np.testing.assert_allclose([stamp_s(m) for m in sens], np.arange(n) / rate, atol=1e-9)
    np.testing.assert_allclose([stamp_s(m) for m in resp], np.arange(n) / rate, atol=1e-9)
    assert len(observer.clock) >= n
    dt = 1.0 / rate
    _, a_k = make_ground_motion("sine", dt=dt, duration=duration, sine_amplitude=2.0, sine_frequency=3.0)
    F = np.tile(incidence_matrix(model) @ s, (n, 1))  # the answer to sample k acts over [t_k, t_k+1)
    X, ACC = simulate(model, a_k, dt, floor_forces=F)
    np.testing.assert_allclose([m.position for m in sens], X[:, [0, 1, 2, 3, 4, 5]], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose([m.position for m in resp], X[:, :3], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose([m.velocity for m in resp], X[:, 3:], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose([g.accel.linear.x for g in observer.ground[:n]], a_k, rtol=1e-9, atol=1e-12)
    if plant.kind == "sim":  # absolute acceleration with the force applied over [t_k, t_k+1)
        np.testing.assert_allclose([m.effort for m in resp], ACC, rtol=1e-7, atol=1e-9)
    else:  # measured with the sensor frame, i.e. with the force held before the answer to sample k
        F_before = np.vstack([np.zeros((1, 3)), F[:-1]])
        Minv = np.linalg.inv(StructureSimulator(model, dt).M)
        ACC_before = ACC - (F - F_before) @ Minv.T  # acceleration is affine in the force acting at t_k
        np.testing.assert_allclose([m.effort for m in resp], ACC_before, rtol=1e-7, atol=1e-9)
    rc = plant.close()
    assert all(v == 0 for v in rc.values()), (rc, plant.output())
    out = plant.output()
    if plant.kind == "sim":
        assert "lockstep timeouts 0" in out, out
    else:
        st = plant.daq_stats()
        assert st["lockstep_timeouts"] == 0 and st["samples"] == n, st


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
