"""``passive_emulation`` follows a design push: a real ``active-controller`` process emulates the design's passive
story devices, then ``p.*`` is pushed at runtime (as the design node pushes a new design) and the emulated forces
on ``controller/passive_forces`` are the new devices' from the next sample on.  Expected forces by hand from the
samples sent: ``-k_i (q_i - q_{i-1}) - c_i (qdot_i - qdot_{i-1})`` on story ``i``'s actuator."""

from __future__ import annotations

import numpy as np
import pytest
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from independent import design_fingerprint
from ros_harness import NodeProcess, TopicObserver, ros_env
from sensor_msgs.msg import JointState

# may run beside another test (pytest.ini, marker parallel): samples sent by the test, exact forces
pytestmark = pytest.mark.parallel

MODEL = "lu-skelton-5story"
RATE = 100.0


def _device(model, kind: str, story: int) -> int:  # noqa: ANN001 - a BuildingModel
    return next(i for i, d in enumerate(model.devices) if d.kind == kind and d.location == story)


def _by_hand(model, p: np.ndarray, y: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """The emulated story force per actuator (one brace per story, story order) for the sample ``y``."""
    names = model.sensor_names

    def sig(floor: int, quantity: str) -> float:
        return 0.0 if floor == 0 else float(y[names.index(f"floor_{floor}.{quantity}")])

    out = np.zeros(model.n_floors)
    for i, dev in enumerate(model.devices):
        s = dev.location
        if p[i] == 0.0:
            continue
        quantity = "position" if dev.kind == "stiffness" else "velocity"
        out[s - 1] += -p[i] * (sig(s, quantity) - sig(s - 1, quantity))
    return out


@pytest.mark.timeout(120)
def test_emulated_passive_forces_are_rebuilt_when_p_is_pushed(tmp_path, ros_domain) -> None:  # noqa: ANN001
    model = load_model(MODEL)
    p0 = np.zeros(len(model.devices))
    p0[_device(model, "stiffness", 1)] = 0.1
    p0[_device(model, "damping", 1)] = 0.05
    K = solve_step_a(standard_plant(build_plant(model), p0), 10.0).controller
    design = tmp_path / "design.yaml"
    save_design(design, {"model": MODEL, "mode": "hybrid", "gamma1": 10.0, "design_id": "emulated-push",
                         "p": model.p_to_dict(p0),
                         "controller": controller_to_dict(K, model.sensor_names, model.input_names)}, model)
    proc = NodeProcess("active-controller", ros_env(tmp_path, ros_domain), tmp_path, name="controller",
                       params={"design_file": str(design), "sample_rate": RATE, "stale_timeout": 10.0,
                               "passive_emulation": True,
                               # the samples are random numbers, not a moving structure: no sensor-truth checks
                               "sensor_checks": False, "plausibility": False})
    obs = TopicObserver(ros_domain, "passive_push_tester")
    try:
        passive: dict[tuple[int, int], JointState] = {}
        obs.subscribe("/controller/passive_forces", JointState,
                      lambda m: passive.__setitem__((m.header.stamp.sec, m.header.stamp.nanosec), m))
        pub = obs.publisher("/structure/sensors", JointState)
        assert obs.spin_until(lambda: obs.matched(["/controller/passive_forces"], ["/structure/sensors"]), 30.0), \
            proc.output()
        obs.spin_for(0.3)
        rng = np.random.default_rng(3)
        k = 0

        def send() -> tuple[np.ndarray, np.ndarray]:
            """One sample; (the sample, its emulated forces as published)."""
            nonlocal k
            y = rng.normal(scale=0.01, size=len(model.sensor_names))
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(1000 * 10**9 + round(k * 1e9 / RATE), 10**9)
            msg.name = list(model.sensor_names)
            msg.position = y.tolist()
            k += 1
            key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            pub.publish(msg)
            assert obs.spin_until(lambda: key in passive, 5.0), proc.output()
            return y, np.array(passive[key].effort)

        for _ in range(5):  # the design's devices
            y, got = send()
            np.testing.assert_allclose(got, _by_hand(model, p0, y), rtol=1e-12, atol=1e-15)
            assert got[0] != 0.0 and np.all(got[1:] == 0.0)

        p1 = p0.copy()  # a new design: story 1 stiffer, a device on story 2, story 1's damper removed
        p1[_device(model, "stiffness", 1)] = 0.2
        p1[_device(model, "stiffness", 2)] = 0.05
        p1[_device(model, "damping", 1)] = 0.0
        pushed = {f"p.{n}": float(v) for n, v in model.p_to_dict(p1).items()}
        # a new p is a new design: its own id and the fingerprint of the model at p1 with the K in force
        pushed["design_id"] = "emulated-push-2"
        pushed["design_fingerprint"] = design_fingerprint(MODEL, model.p_to_dict(p1),
                                                          {"Ac": K.Ac, "Bc": K.Bc, "Cc": K.Cc, "Dc": K.Dc})
        results = obs.set_parameters_atomically("/active_controller", pushed)
        assert results.successful, results.reason

        for _ in range(5):  # from the next sample on: the pushed devices
            y, got = send()
            np.testing.assert_allclose(got, _by_hand(model, p1, y), rtol=1e-12, atol=1e-15)
            assert got[1] != 0.0 and np.all(got[2:] == 0.0)
            assert not np.allclose(got, _by_hand(model, p0, y))  # not the old devices'

    finally:
        obs.close()
        rc = proc.stop()
    assert rc == 0, proc.output()
