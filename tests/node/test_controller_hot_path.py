"""A design push during a run does not stall the controller's samples (issue 18, item 4).

The ``active-controller`` process answers a 200 Hz sensor stream (smooth floor motion of the lab building, sensor
checks and plausibility on) while the test pushes another design the way ``hybrid-design-node`` does: the eight
controller matrices, every ``p.<device>`` and the ``design_id`` in one ``set_parameters_atomically`` call.  The new
``p`` makes the node rebuild the validation plant, validate and discretise the new ``K``, derive the plausibility
limits and the actuators' capacity (a frequency sweep): the work that used to stall the hot path for 0.2-0.75 s.

The executor that answers the push keeps answering the samples meanwhile: at least half of the samples sent
during the push (from the request to the reply) must have their command before the reply arrives (a stalled
executor answers none of them before it), whatever the machine's load; the late samples (command more than a period
after the sample) during the push and in as many samples before it are printed.  The hot path's own cost of the
switch (at most one sample) is counted without DDS in tests/unit/test_switch_off_hot_path.py and measured by
``benchmarks/bench_design_push.py``.  The commands after the push are checked against the new design discretised by
scipy (the switch happened).
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ssig
from design_push import design_push_params, second_design
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import Controller, build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from rclpy.qos import QoSProfile
from ros_harness import NodeProcess, TopicObserver, ros_env
from sensor_msgs.msg import JointState

MODEL = "lab-5story-si"
RATE = 200.0
T = 1.0 / RATE
#: floor forces (the check of the switch) every n-th sample only: the test process must keep up with the commands
MONITOR_EVERY = 10


def write_design(tmp: Path, model_name: str, gamma: float) -> tuple[Path, Controller]:
    model = load_model(model_name)
    p = np.zeros(len(model.devices))
    K = solve_step_a(standard_plant(build_plant(model), p), gamma).controller
    summary = {"model": model_name, "mode": "active", "gamma1": gamma, "design_id": "push-a", "p": model.p_to_dict(p),
               "controller": controller_to_dict(K, model.sensor_names, model.input_names)}
    path = tmp / "design.yaml"
    save_design(path, summary, model)
    return path, K


def motion(k: int, amp: float = 0.004) -> list[float]:
    """Floor motion at sample k (m, m/s): displacements of floors 1-5 at 1.5 Hz, exact velocities of 1, 3, 5."""
    w, t = 2 * math.pi * 1.5, k * T
    x = [amp * (1 + 0.2 * i) * math.sin(w * t + 0.1 * i) for i in range(5)]
    v = [amp * (1 + 0.2 * i) * w * math.cos(w * t + 0.1 * i) for i in (0, 2, 4)]
    return x + v


class Stream:
    """Publishes the sensor stream at ``RATE`` from this process and times every answer."""

    def __init__(self, obs: TopicObserver, names: list[str]) -> None:
        self.obs, self.names = obs, names
        self.sent: dict[int, float] = {}
        self.answered: dict[int, float] = {}
        self.efforts: dict[int, np.ndarray] = {}
        qos = QoSProfile(depth=100)
        self.pub = obs.publisher("/structure/sensors", JointState, qos)
        # the commands raw (the stamp read from the CDR: no message conversion, so this process keeps up at 500 Hz)
        obs.node.create_subscription(JointState, "/actuators/command", self._on_command, qos, raw=True)
        obs.subscribe("/controller/floor_forces", JointState, self._on_forces, qos)
        self.forces: dict[int, np.ndarray] = {}
        self.k = 0
        self.t0 = 0.0

    @staticmethod
    def _index(m: JointState) -> int:
        return round(((m.header.stamp.sec - 1000) * 10**9 + m.header.stamp.nanosec) * 1e-9 / T)

    def _on_command(self, data: bytes) -> None:
        t = time.perf_counter()
        sec, nanosec = struct.unpack_from("<iI", data, 4)  # CDR: 4-byte encapsulation, then header.stamp
        k = round(((sec - 1000) * 10**9 + nanosec) * 1e-9 / T)
        if k not in self.answered:
            self.answered[k] = t

    def _on_forces(self, m: JointState) -> None:
        self.forces[self._index(m)] = np.asarray(m.effort, float)

    def run(self, n: int, during: object = None) -> None:
        """Publish ``n`` samples on the sample clock; ``during(k)`` is called after sample k is out."""
        if self.k == 0:
            self.t0 = time.perf_counter()
        for _ in range(n):
            due = self.t0 + self.k * T
            while (left := due - time.perf_counter()) > 0:
                self.obs.executor.spin_once(timeout_sec=min(left, 0.001))
            msg = JointState()
            ns = 1000 * 10**9 + round(self.k * T * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
            msg.header.frame_id = "ground"
            msg.name = self.names
            msg.position = motion(self.k)
            self.sent[self.k] = time.perf_counter()
            self.pub.publish(msg)
            if callable(during):
                during(self.k)
            self.k += 1

    def late(self, first: int, last: int) -> list[int]:
        """Samples ``first..last`` whose answer came more than a period after they were sent (or never)."""
        return [k for k in range(first, last + 1)
                if self.answered.get(k, math.inf) - self.sent[k] > T]


@pytest.mark.timeout(120)
def test_a_design_push_mid_run_is_prepared_while_the_samples_are_answered(tmp_path: Path, ros_domain: int) -> None:
    path, K_a = write_design(tmp_path, MODEL, 50.0)
    p_b, K_b = second_design(MODEL)
    proc = NodeProcess("active-controller", ros_env(tmp_path, ros_domain), tmp_path, name="ctl",
                       params={"design_file": str(path), "sample_rate": RATE, "stale_timeout": 0.5,
                               "monitor_rate": RATE / MONITOR_EVERY})
    obs = TopicObserver(ros_domain, "push_tester")
    try:
        stream = Stream(obs, load_model(MODEL).sensor_names)
        status = obs.subscribe("/controller/status", DiagnosticArray)
        client = obs.parameter_client("/active_controller")
        assert obs.spin_until(lambda: stream.pub.get_subscription_count() > 0 and client.services_are_ready()
                              and obs.node.count_publishers("/actuators/command") > 0, 30.0), proc.tail()
        # the switch's worker process is up (it starts at configure; its imports take seconds on a loaded machine)
        assert obs.spin_until(lambda: bool(status) and {kv.key: kv.value for kv in status[-1].status[0].values}
                              .get("switch_worker") == "ready", 60.0), proc.tail()
        stream.run(round(1.5 * RATE))  # 1.5 s: warm-up and the baseline
        push: dict[str, object] = {}

        def start_push(k: int) -> None:
            if k == 3 * round(RATE):
                push["future"] = client.set_parameters_atomically(design_push_params(MODEL, K_b, p_b, "push-b"))
                push["k0"] = k
            fut = push.get("future")
            if fut is not None and "k1" not in push and fut.done():
                push["k1"], push["t_reply"] = k, time.perf_counter()

        stream.run(round(3.5 * RATE), start_push)  # the push at 3 s
        while "k1" not in push and stream.k < 40 * RATE:  # a loaded machine: the stream runs on until it is answered
            stream.run(round(0.5 * RATE), start_push)
        assert "k1" in push, f"the push was not answered within 35 s of the stream: {proc.tail()}"
        stream.run(round(2.5 * RATE))  # samples after the switch for the check below (>= 38 with floor forces)
        res = push["future"].result().result
        assert res.successful, res.reason
        obs.spin_for(0.2)
        k0, k1 = int(push["k0"]), int(push["k1"])
        during = stream.late(k0, k1 + 2)
        n = k1 + 3 - k0
        baseline = stream.late(k0 - n, k0 - 1)  # as many samples just before the push: the machine's own lateness
        # the samples were answered while the push was being prepared (a stalled executor answers none of them
        # before the reply): at least half of those sent during the push, whatever the machine's load
        t_reply = float(push["t_reply"])  # type: ignore[arg-type]
        served = [k for k in range(k0, k1) if stream.answered.get(k, math.inf) < t_reply]
        print(f"push answered after {k1 - k0} samples ({(k1 - k0) * T * 1e3:.0f} ms of stream), {len(served)} of "
              f"them answered before the reply; late samples during it: {len(during)}; in as many samples before "
              f"it: {len(baseline)}")
        assert k1 - k0 >= 4, "the push was too quick to tell"
        assert len(served) >= (k1 - k0) / 2, (len(served), k1 - k0)
        # the switch happened: the floor forces after it follow the new design (scipy ZOH) from some state
        st = {kv.key: kv.value for kv in status[-1].status[0].values} if status else {}
        assert obs.spin_until(lambda: bool(status) and {kv.key: kv.value for kv in status[-1].status[0].values}
                              .get("design_id") == "push-b", 3.0), st
        Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((K_b.Ac, K_b.Bc, K_b.Cc, K_b.Dc), T, method="zoh")
        ks = [k for k in range(k1 + round(0.6 * RATE), stream.k) if k in stream.forces]
        assert len(ks) > 20
        U = np.array([stream.forces[k] for k in ks])
        # fit the controller state at sample ks[0], then the residual of K_b's difference equation at every sample
        # with floor forces (the state propagated through all samples between them)
        n = Ad.shape[0]
        Phi, rows = np.eye(n), []
        x_forced = np.zeros(n)
        pred = []
        for k in range(ks[0], ks[-1] + 1):
            y = np.array(motion(k))
            if k in stream.forces:
                rows.append(Cd @ Phi)
                pred.append(Cd @ x_forced + Dd @ y)
            x_forced = Ad @ x_forced + Bd @ y
            Phi = Ad @ Phi
        A = np.vstack(rows)
        x0, *_ = np.linalg.lstsq(A, (U - np.array(pred)).ravel(), rcond=None)
        resid = np.abs(A @ x0 + np.array(pred).ravel() - U.ravel()).max()
        assert resid < 1e-6 * max(1.0, np.abs(U).max()), resid
    finally:
        obs.close()
        rc = proc.stop()
    assert rc == 0, proc.tail()
