"""Node-level tests of ``active-controller``: the process against a tester node in the test's claimed ROS domain
(``ros_domain``, tests/ros_harness.py): commands, malformed messages, controller switches, stale sensors and
tendons; then its parameter table, namespaced topics, safety at runtime, monitoring and summary file.

Expected values are computed independently of the core: the design is discretised with
``scipy.signal.cont2discrete`` and stepped by hand; the story forces of the lu-skelton braces (angle 0, no
limits) are the floor forces summed from the roof down (``s_i = u_i + s_{i+1}``); ranges are read from the
parameter descriptors.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
import scipy.signal as ssig
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import Controller, build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from independent import design_fingerprint
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from ros_harness import NodeProcess, TopicObserver, ros_env
from sensor_msgs.msg import JointState

RATE = 100.0
T = 1.0 / RATE
MODEL = "lu-skelton-5story"
#: The samples here are synthetic (random, constant or ramps), not the motion of a structure: the sensor-truth
#: checks (a random displacement disagrees with its random velocity) are off and the plausibility limits are those of
#: a 4 g design PGA (white noise jumps from sample to sample as no floor does);
#: tests/node/test_controller_sensor_faults.py runs the checks at the design PGA on a simulated building.
SYNTHETIC = {"sensor_checks": False, "plausibility_pga": 4.0 * 9.80665}


@pytest.fixture(scope="module")
def designs() -> dict[str, Controller]:
    model = load_model(MODEL)
    sp = standard_plant(build_plant(model), np.zeros(len(model.devices)))
    return {"g10": solve_step_a(sp, 10.0).controller, "g20": solve_step_a(sp, 20.0).controller}


@pytest.fixture(scope="module")
def design_file(designs: dict[str, Controller], tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = load_model(MODEL)
    summary = {"model": MODEL, "mode": "active", "gamma1": 10.0, "design_id": "node-test-g10",
               "p": model.p_to_dict(np.zeros(len(model.devices))),
               "controller": controller_to_dict(designs["g10"], model.sensor_names, model.input_names)}
    path = tmp_path_factory.mktemp("design") / "design.yaml"
    save_design(path, summary, model)
    return path


class Reference:
    """Independent discrete controller: ``scipy.signal.cont2discrete`` (ZOH) stepped by hand."""

    def __init__(self, K: Controller, period: float = T) -> None:
        self.Ad, self.Bd, self.Cd, self.Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), period, method="zoh")
        self.x = np.zeros(K.Ac.shape[0])

    def step(self, y: np.ndarray) -> np.ndarray:
        u = self.Cd @ self.x + self.Dd @ y
        self.x = self.Ad @ self.x + self.Bd @ y
        return u


def story_forces_braces(u: np.ndarray) -> np.ndarray:
    """Story forces of one brace per story (angle 0): floor force u_j = s_j - s_{j+1} -> cumulative sum."""
    return np.cumsum(u[::-1])[::-1]


class Harness(TopicObserver):
    """The node under test as a subprocess, plus the test node publishing samples and keeping the answers by stamp."""

    def __init__(self, design_file: Path, tmp: Path, domain: int, rate: float = RATE, model: str = MODEL,
                 params: dict | None = None) -> None:
        self.period = 1.0 / rate
        self.process = NodeProcess("active-controller", ros_env(tmp, domain), tmp, name="node",
                                   params={"design_file": str(design_file), "sample_rate": rate,
                                           "stale_timeout": 1.0, **SYNTHETIC, **(params or {})})
        super().__init__(domain, "active_controller_tester")
        self.commands: dict[tuple[int, int], JointState] = {}
        self.forces: dict[tuple[int, int], JointState] = {}
        self.tensions: dict[tuple[int, int], JointState] = {}
        for topic, by_stamp in (("/actuators/command", self.commands), ("/controller/floor_forces", self.forces),
                                ("/actuators/tendon_tension", self.tensions)):
            self.subscribe(topic, JointState, lambda m, d=by_stamp: d.__setitem__(self._key(m), m))
        self.status = self.subscribe("/controller/status", DiagnosticArray)
        self.pub = self.publisher("/structure/sensors", JointState)
        self.names = load_model(model).sensor_names
        self.k = 0
        self.t0 = 1000
        ok = self.spin_until(lambda: self.matched(["/actuators/command", "/controller/floor_forces",
                                                   "/controller/status"], ["/structure/sensors"])
                             and self.parameter_client("/active_controller").services_are_ready(), 20.0)
        assert ok, f"node did not come up: {self.read_log()}"
        self.spin_for(0.3)  # let the reverse direction of discovery settle

    @staticmethod
    def _key(m: JointState) -> tuple[int, int]:
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    def read_log(self) -> str:
        return self.process.output()

    def send(self, values: list[float], names: list[str] | None = None, timeout: float = 5.0) -> tuple:
        """Publish one sample with the next stamp; return (command, floor_forces) answering it."""
        msg = JointState()
        ns = self.t0 * 10**9 + round(self.k * self.period * 1e9)
        self.k += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
        msg.header.frame_id = "ground"
        msg.name = list(self.names if names is None else names)
        msg.position = [float(v) for v in values]
        key = self._key(msg)
        self.pub.publish(msg)
        ok = self.spin_until(lambda: key in self.commands and key in self.forces, timeout)
        assert ok, f"no answer to sample {key}: {self.read_log()}"
        return self.commands[key], self.forces[key]

    def last_status(self, cond: Callable[[dict[str, str]], bool], timeout: float = 4.0) -> dict[str, str]:
        def values() -> dict[str, str]:
            return {kv.key: kv.value for kv in self.status[-1].status[0].values} if self.status else {}
        self.spin_until(lambda: bool(self.status) and cond(values()), timeout)
        return values()

    def close(self, sig: int = signal.SIGINT) -> int:
        try:
            super().close()
        finally:
            rc = self.process.stop(sig)
        return rc


@pytest.fixture()
def harness(design_file: Path, tmp_path: Path, ros_domain: int) -> Iterator[Harness]:
    h = Harness(design_file, tmp_path, ros_domain)
    yield h
    rc = h.close()
    assert rc == 0, f"node exited with {rc}: {h.read_log()}"


def _samples(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return 0.05 * rng.standard_normal((n, 8))


@pytest.mark.timeout(60)
def test_commands_match_offline_discrete_controller(harness: Harness, designs: dict[str, Controller]) -> None:
    ref = Reference(designs["g10"])
    for y in _samples(60, 1):
        cmd, forces = harness.send(list(y))
        u = ref.step(y)
        assert list(forces.name) == [f"floor_{j}.force" for j in range(1, 6)]
        np.testing.assert_allclose(forces.effort, u, rtol=1e-9, atol=1e-12)
        assert list(cmd.name) == [f"story_{i}.brace" for i in range(1, 6)]
        np.testing.assert_allclose(cmd.effort, story_forces_braces(u), rtol=1e-9, atol=1e-12)
        assert cmd.header.frame_id == "ground"
    st = harness.last_status(lambda v: v.get("count.valid") == "60")
    assert st["state"] == "running" and st["design_id"] == "node-test-g10" and st["count.valid"] == "60"


@pytest.mark.timeout(60)
def test_start_handshake_repeat_answered_with_the_same_command_state_stepped_once(
        harness: Harness, designs: dict[str, Controller]) -> None:
    """A lock-step plant repeats sample 0 until its answer arrives: each copy (same stamp and values, 50 ms apart)
    is answered with the same command, no floor_forces again, the state advanced once (the next commands are the
    reference controller's stepped once per distinct sample); counted ``repeats_answered``, not a sample."""
    ref = Reference(designs["g10"])
    ys = _samples(20, 7)
    cmd0, _ = harness.send(list(ys[0]))
    u0 = ref.step(ys[0])
    key = Harness._key(cmd0)
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = key
    msg.header.frame_id = "ground"
    msg.name, msg.position = list(harness.names), [float(v) for v in ys[0]]
    for _ in range(2):  # the handshake's copies
        harness.spin_for(0.05)
        harness.pub.publish(msg)
    answers = harness.messages["/actuators/command"]
    assert harness.spin_until(lambda: sum(Harness._key(m) == key for m in answers) == 3, 5.0), harness.read_log()
    for m in answers:
        if Harness._key(m) == key:
            np.testing.assert_allclose(m.effort, story_forces_braces(u0), rtol=1e-9, atol=1e-12)
    for y in ys[1:]:
        cmd, forces = harness.send(list(y))
        u = ref.step(y)
        np.testing.assert_allclose(forces.effort, u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(cmd.effort, story_forces_braces(u), rtol=1e-9, atol=1e-12)
    assert sum(Harness._key(m) == key for m in harness.messages["/controller/floor_forces"]) == 1
    st = harness.last_status(lambda v: v.get("count.valid") == "20")
    assert (st["count.valid"], st["count.repeats_answered"], st["count.repeated_stamp"]) == ("20", "2", "0"), st
    assert st["samples"] == "20" and st["state"] == "running", st


@pytest.mark.timeout(60)
def test_malformed_messages_zero_force_counted_and_node_survives(harness: Harness,
                                                                 designs: dict[str, Controller]) -> None:
    ref = Reference(designs["g10"])
    ys = _samples(30, 2)
    for y in ys[:10]:
        harness.send(list(y))
        ref.step(y)
    bad = [list(ys[10]), list(ys[10]), list(ys[10][:7]), list(ys[10])]
    bad[0][2] = float("nan")
    bad[1][5] = float("inf")
    names_bad = [None, None, None, harness.names[:7] + ["floor_9.velocity"]]
    for values, names in zip(bad, names_bad):
        cmd, forces = harness.send(values, names)
        assert np.all(np.asarray(cmd.effort) == 0.0) and len(cmd.effort) == 5
        assert np.all(np.asarray(forces.effort) == 0.0)
    assert harness.process.alive()
    # Valid samples continue from the state the bad samples never touched.
    for y in ys[11:20]:
        _, forces = harness.send(list(y))
        np.testing.assert_allclose(forces.effort, ref.step(y), rtol=1e-9, atol=1e-12)
    st = harness.last_status(lambda v: v.get("count.valid") == "19")
    assert st["count.non_finite"] == "2" and st["count.wrong_length"] == "1" and st["count.unknown_name"] == "1"
    assert st["malformed"] == "4" and st["state"] == "running"


def _k_params(K: Controller, design_id: str | None = "pushed", model: str = MODEL) -> list[Parameter]:
    """``K`` as parameters, with a ``design_id`` (None: none) and the fingerprint of ``model`` at p = 0 with it
    (computed here from its definition: SHA-256 of the JSON of model name, p and K, 16 hex digits)."""
    out = []
    for k in ("Ac", "Bc", "Cc", "Dc"):
        M = np.asarray(getattr(K, k), float)
        out.append(Parameter(k, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in M.ravel()]))
        out.append(Parameter(f"{k}_shape", Parameter.Type.INTEGER_ARRAY, [int(s) for s in M.shape]))
    if design_id is not None:
        out.append(Parameter("design_id", Parameter.Type.STRING, design_id))
        out.append(Parameter("design_fingerprint", Parameter.Type.STRING, _fingerprint(K, model)))
    return out


def _fingerprint(K: Controller, model: str = MODEL) -> str:
    mats = {k: np.asarray(getattr(K, k), float) for k in ("Ac", "Bc", "Cc", "Dc")}
    return design_fingerprint(model, {d: 0.0 for d in load_model(model).device_names}, mats)


def _set(h: Harness, params: list[Parameter]) -> object:
    return h.set_parameters_atomically("/active_controller", params)


@pytest.mark.timeout(60)
def test_invalid_K_rejected_old_K_kept_then_valid_K_switches_bumplessly(harness: Harness,
                                                                        designs: dict[str, Controller]) -> None:
    K10, K20 = designs["g10"], designs["g20"]
    ref = Reference(K10)
    ys = _samples(40, 3)
    for y in ys[:10]:
        harness.send(list(y))
        ref.step(y)
    # Destabilising: a huge positive displacement feedback (negative stiffness).
    Dbad = K10.Dc.copy()
    Dbad[:, :5] += 1e3 * np.eye(5)
    res = _set(harness, _k_params(Controller(K10.Ac, K10.Bc, K10.Cc, Dbad)))
    assert not res.successful and "unstable" in res.reason
    # NaN and inconsistent shapes.
    Anan = K10.Ac.copy()
    Anan[0, 0] = np.nan
    res = _set(harness, _k_params(Controller(Anan, K10.Bc, K10.Cc, K10.Dc)))
    assert not res.successful and "NaN" in res.reason
    res = _set(harness, _k_params(Controller(K10.Ac, K10.Bc.reshape(8, 10), K10.Cc, K10.Dc)))  # Bc_shape [8, 10]
    assert not res.successful and "Bc" in res.reason
    res = _set(harness, [Parameter("sample_rate", Parameter.Type.DOUBLE, 0.2)])  # far too slow
    assert not res.successful and "sampled closed loop" in res.reason
    # Old K still in the parameters and still running.
    got = harness.get_parameters("/active_controller", ["Dc", "sample_rate"])
    np.testing.assert_array_equal(np.asarray(got["Dc"]).reshape(5, 8), K10.Dc)
    assert got["sample_rate"] == RATE
    last = None
    for y in ys[10:20]:
        _, forces = harness.send(list(y))
        last = ref.step(y)
        np.testing.assert_allclose(forces.effort, last, rtol=1e-9, atol=1e-12)
    # The 1 Hz status shows the four rejections; samples keep coming meanwhile (stale_timeout 1 s: a pause would reset
    # the controller state and the switch below could not be bumpless).
    keep_alive = iter(_samples(100, 7))
    st = harness.last_status(lambda v: v.get("count.rejected_K") == "4", timeout=0.0)
    while st.get("count.rejected_K") != "4" and (y := next(keep_alive, None)) is not None:
        _, forces = harness.send(list(y))
        last = ref.step(y)
        np.testing.assert_allclose(forces.effort, last, rtol=1e-9, atol=1e-12)
        st = harness.last_status(lambda v: v.get("count.rejected_K") == "4", timeout=0.05)
    assert st["count.rejected_K"] == "4" and st["design_id"] == "node-test-g10"
    assert st["design_fingerprint"] == _fingerprint(K10), st
    # Refused before any validation: K = 0; a new K under the running id or none; another model's fingerprint
    # (a K of the same shape made for another building); the running design renamed
    zero = Controller(np.zeros_like(K20.Ac), np.zeros_like(K20.Bc), np.zeros_like(K20.Cc), np.zeros_like(K20.Dc))
    res = _set(harness, _k_params(zero, "zero"))
    assert not res.successful and "all zero" in res.reason, res.reason
    for did in (None, "node-test-g10"):
        res = _set(harness, _k_params(K20, did))
        assert not res.successful and "its own design_id" in res.reason, res.reason
    res = _set(harness, _k_params(K20, "node-test-g20", model="lab-5story-si"))
    assert not res.successful and "design_fingerprint" in res.reason and "another model or p" in res.reason
    res = _set(harness, [Parameter("design_id", Parameter.Type.STRING, "renamed")])
    assert not res.successful and "changes only with a new K" in res.reason, res.reason
    # A valid new K with a new id: accepted, first command after the switch equals the last one before it.
    res = _set(harness, _k_params(K20, "node-test-g20"))
    assert res.successful, res.reason
    _, forces = harness.send(list(ys[20]))
    np.testing.assert_allclose(forces.effort, last, rtol=0, atol=1e-9 * np.abs(last).max())
    st = harness.last_status(lambda v: v.get("design_id") == "node-test-g20")
    assert st["design_id"] == "node-test-g20" and st["design_fingerprint"] == _fingerprint(K20)
    # Afterwards the outputs obey K20's difference equation (and not K10's) from some state, once the
    # transfer offset (if any, at most 50 samples) has faded: fit the state, check the residual.
    ys_after = _samples(70, 5)
    us_after = [np.asarray(harness.send(list(y))[1].effort) for y in ys_after]
    assert _fit_residual(Reference(K20), ys_after[55:], us_after[55:]) < 1e-7
    assert _fit_residual(Reference(K10), ys_after[55:], us_after[55:]) > 1e-3


def _fit_residual(ref: Reference, ys: np.ndarray, us: list[np.ndarray]) -> float:
    """Relative residual of u[i] - Dd y[i] = Cd (Ad^i x0 + sum_l Ad^(i-1-l) Bd y[l]) fitted over x0."""
    rows, rhs = [], []
    forced = np.zeros(ref.Ad.shape[0])
    P = np.eye(ref.Ad.shape[0])
    for y, u in zip(ys, us):
        rows.append(ref.Cd @ P)
        rhs.append(u - ref.Dd @ y - ref.Cd @ forced)
        forced = ref.Ad @ forced + ref.Bd @ y
        P = ref.Ad @ P
    A, b = np.vstack(rows), np.concatenate(rhs)
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    return float(np.linalg.norm(A @ x - b) / np.linalg.norm(np.concatenate(us)))


@pytest.mark.timeout(60)
def test_stale_sensors_zero_force_then_resume(harness: Harness, designs: dict[str, Controller]) -> None:
    ys = _samples(10, 4)
    for y in ys[:5]:
        harness.send(list(y))
    n_before = len(harness.commands)
    t_stop = time.monotonic()
    # stale_timeout = 1 s: zero commands appear from the timer, with safe_hold in the status.
    assert harness.spin_until(lambda: len(harness.commands) > n_before, 5.0)
    assert time.monotonic() - t_stop > 0.9
    zero = [m for m in list(harness.commands.values())[n_before:]]
    assert zero and all(np.all(np.asarray(m.effort) == 0.0) for m in zero)
    st = harness.last_status(lambda v: v.get("state") == "safe_hold")
    assert st["state"] == "safe_hold" and st["count.stale"] == "1"
    # Resumption: the controller state was reset, so the first command is Dd y (independent: ZOH Dd = Dc).
    y = ys[5]
    _, forces = harness.send(list(y))
    np.testing.assert_allclose(forces.effort, designs["g10"].Dc @ y, rtol=1e-9, atol=1e-12)
    st = harness.last_status(lambda v: v.get("state") == "running")
    assert st["state"] == "running"
    assert harness.spin_until(lambda: "controller state reset" in harness.read_log(), 3.0)


@pytest.mark.timeout(60)
def test_si_tendon_model_saturation_and_tensions(lab_design: tuple[Path, Controller], tmp_path: Path,
                                                ros_domain: int) -> None:
    """lab-5story-si: tendons at 30 deg, pretension 1 kN, limit 2 kN, 500 Hz; large requests saturate."""
    model = load_model("lab-5story-si")
    path, K = lab_design
    rate = 500.0
    ys = _samples(30, 6)
    ys *= 5000.0 / np.abs(story_forces_braces(K.Dc @ ys[0])).max()  # first request: |s| up to 5 kN
    # samples far beyond the building's plausible response, to drive the actuators into saturation: the
    # plausibility check and the anti-windup (tests/unit/test_active_controller_core.py) are off, the plain linear
    # law is checked
    h = Harness(path, tmp_path, ros_domain, rate=rate, model=model.name,
                params={"plausibility": False, "anti_windup": "none"})
    try:
        ref = Reference(K, 1.0 / rate)
        cos30 = np.cos(np.deg2rad(30.0))
        saturated = 0
        for y in ys:
            cmd, forces = h.send(list(y))
            u = ref.step(y)
            np.testing.assert_allclose(forces.effort, u, rtol=1e-9, atol=1e-9)
            s = story_forces_braces(u)  # one actuator per story: same incidence as braces
            ta = np.clip(1000.0 + s / (2 * cos30), 0.0, 2000.0)
            tb = np.clip(1000.0 - s / (2 * cos30), 0.0, 2000.0)
            assert list(cmd.name) == [f"story_{i}.tendon" for i in range(1, 6)]
            np.testing.assert_allclose(cmd.effort, (ta - tb) * cos30, rtol=1e-9, atol=1e-9)
            key = (cmd.header.stamp.sec, cmd.header.stamp.nanosec)
            assert h.spin_until(lambda key=key: key in h.tensions, 2.0)
            ten = h.tensions[key]
            assert list(ten.name) == [f"story_{i}.tendon_{ab}" for i in range(1, 6) for ab in "ab"]
            np.testing.assert_allclose(ten.effort, np.column_stack([ta, tb]).ravel(), rtol=1e-9, atol=1e-9)
            saturated += int(np.any(np.abs((ta - tb) * cos30 - s) > 1e-6))
        assert saturated >= 1
    finally:
        rc = h.close(signal.SIGTERM)
    assert rc == 0  # clean exit on SIGTERM too


# ----------------------------------------------------------------------------------------------
# Parameter table, namespaced topics, safety at runtime, monitoring
# ----------------------------------------------------------------------------------------------


def _design(tmp: Path, name: str, gamma: float) -> tuple[Path, Controller]:
    model = load_model(name)
    p = np.zeros(len(model.devices))
    K = solve_step_a(standard_plant(build_plant(model), p), gamma).controller
    summary = {"model": name, "mode": "active", "gamma1": gamma, "design_id": "ctl-test", "p": model.p_to_dict(p),
               "controller": controller_to_dict(K, model.sensor_names, model.input_names)}
    path = tmp / f"{name}.yaml"
    save_design(path, summary, model)
    return path, K


@pytest.fixture(scope="module")
def lab_design(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Controller]:
    return _design(tmp_path_factory.mktemp("lab"), "lab-5story-si", 50.0)


class NamespacedHarness:
    """``active-controller`` as a subprocess in namespace ``ns`` plus a tester node publishing samples, with the
    parameter services called directly (their raw replies are checked) and ``send`` waiting for the command only
    (floor forces may be decimated)."""

    def __init__(self, design_file: Path, tmp: Path, domain: int, params: dict[str, object] | None = None,
                 ns: str = "/lab", model: str = MODEL, rate: float = RATE) -> None:
        self.domain = domain
        env = ros_env(tmp, domain)
        args = ["active-controller", "--ros-args", "-r", f"__ns:={ns}", "-p", f"design_file:={design_file}",
                "-p", f"sample_rate:={rate}"]
        for k, v in {**SYNTHETIC, **(params or {})}.items():
            args += ["-p", f"{k}:={v}"]
        self.ns, self.period = ns, 1.0 / rate
        self.log = open(tmp / "node.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(args, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node("controller_tester", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        qos = QoSProfile(depth=50)
        self.pub = self.node.create_publisher(JointState, f"{ns}/structure/sensors", qos)
        self.commands: dict[tuple[int, int], JointState] = {}
        self.forces: dict[tuple[int, int], JointState] = {}
        self.status: list[DiagnosticArray] = []
        self.node.create_subscription(JointState, f"{ns}/actuators/command",
                                      lambda m: self.commands.__setitem__(self.key(m), m), qos)
        self.node.create_subscription(JointState, f"{ns}/controller/floor_forces",
                                      lambda m: self.forces.__setitem__(self.key(m), m), qos)
        self.node.create_subscription(DiagnosticArray, f"{ns}/controller/status", self.status.append, qos)
        srv = f"{ns}/active_controller"
        self.set_cli = self.node.create_client(SetParametersAtomically, f"{srv}/set_parameters_atomically")
        self.set1_cli = self.node.create_client(SetParameters, f"{srv}/set_parameters")
        self.list_cli = self.node.create_client(ListParameters, f"{srv}/list_parameters")
        self.desc_cli = self.node.create_client(DescribeParameters, f"{srv}/describe_parameters")
        self.names = load_model(model).sensor_names
        self.k = 0
        ok = self.spin_until(lambda: self.pub.get_subscription_count() > 0 and self.set_cli.service_is_ready()
                             and self.node.count_publishers(f"{ns}/actuators/command") > 0, 20.0)
        assert ok, f"node did not come up: {self.read_log()}"
        time.sleep(0.3)

    @staticmethod
    def key(m: JointState) -> tuple[int, int]:
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    def read_log(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.01)
        return cond()

    def send(self, values: list[float], stamp_ns: int | None = None, wait: bool = True) -> tuple[int, int]:
        """Publish one sample (next stamp unless given); wait for its command; return its stamp key."""
        ns = 1000 * 10**9 + round(self.k * self.period * 1e9) if stamp_ns is None else stamp_ns
        self.k += 1
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
        msg.name = list(self.names)
        msg.position = [float(v) for v in values]
        key = self.key(msg)
        self.pub.publish(msg)
        if wait:
            assert self.spin_until(lambda: key in self.commands, 5.0), f"no answer to {key}: {self.read_log()}"
        return key

    def call(self, cli: object, req: object, timeout: float = 10.0) -> object:
        fut = cli.call_async(req)
        assert self.spin_until(fut.done, timeout), "service call timed out"
        return fut.result()

    def change_state(self, label: str) -> bool:
        """A lifecycle transition (``activate`` = arm, ``deactivate`` = disarm) through ``~/change_state``."""
        cli = self.node.create_client(ChangeState, f"{self.ns}/active_controller/change_state")
        assert self.spin_until(cli.service_is_ready, 10.0), "no lifecycle service"
        req = ChangeState.Request()
        req.transition.label = label
        return bool(self.call(cli, req).success)

    def set(self, params: list[Parameter]) -> object:
        req = SetParametersAtomically.Request()
        req.parameters = [p.to_parameter_msg() for p in params]
        return self.call(self.set_cli, req).result

    def last_status(self, cond: Callable[[dict[str, str]], bool], timeout: float = 4.0) -> dict[str, str]:
        def values() -> dict[str, str]:
            return {kv.key: kv.value for kv in self.status[-1].status[0].values} if self.status else {}
        self.spin_until(lambda: bool(self.status) and cond(values()), timeout)
        return values()

    def close(self, sig: int = signal.SIGINT) -> int:
        try:
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.ctx)
        finally:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
            try:
                rc = self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                rc = self.proc.wait()
            self.log.close()
        return rc


@pytest.fixture()
def node(design_file: Path, tmp_path: Path, ros_domain: int) -> Iterator[NamespacedHarness]:
    n = NamespacedHarness(design_file, tmp_path, ros_domain, params={"disarm_ramp_s": 0.0})
    yield n
    assert n.close() == 0, n.read_log()


@pytest.mark.timeout(60)
def test_parameter_table_declared_ranges_and_refusals(node: NamespacedHarness) -> None:
    from active_controller.parameters import CONTROLLER_PARAMETERS

    req = ListParameters.Request()
    listed = set(node.call(node.list_cli, req).result.names)
    model = load_model(MODEL)
    derived = {f"p.{d}" for d in model.device_names} | {f"{k}{s}" for k in ("Ac", "Bc", "Cc", "Dc")
                                                         for s in ("", "_shape")}
    table = {p.name for p in CONTROLLER_PARAMETERS}
    assert listed - {"use_sim_time", "start_type_description_service"} == table | derived
    dreq = DescribeParameters.Request()
    dreq.names = ["stale_timeout", "sample_rate", "design_file"]
    descs = node.call(node.desc_cli, dreq).descriptors
    assert all(d.description for d in descs) and descs[2].read_only and not descs[0].read_only
    assert descs[1].floating_point_range[0].to_value == 100000.0
    # stale_timeout 1e9 would disable the watchdog: refused naming the range, old value kept
    res = node.set([Parameter("stale_timeout", Parameter.Type.DOUBLE, 1e9)])
    assert not res.successful and "stale_timeout" in res.reason and "[0.001, 10]" in res.reason, res.reason
    res = node.set([Parameter("sample_rate", Parameter.Type.DOUBLE, 1e12)])
    assert not res.successful and "100000" in res.reason, res.reason
    res = node.set([Parameter("discretisation", Parameter.Type.STRING, "euler")])
    assert not res.successful and "'zoh', 'tustin'" in res.reason, res.reason
    res = node.set([Parameter("design_file", Parameter.Type.STRING, "/tmp/x.yaml")])
    assert not res.successful
    # an unknown parameter is refused naming it (both services)
    res = node.set([Parameter("stale_timout", Parameter.Type.DOUBLE, 1.0)])
    assert not res.successful and "stale_timout" in res.reason, res.reason
    sreq = SetParameters.Request()
    sreq.parameters = [Parameter("sample_rat", Parameter.Type.DOUBLE, 1.0).to_parameter_msg()]
    res = node.call(node.set1_cli, sreq).results[0]
    assert not res.successful and "sample_rat" in res.reason, res.reason
    res = node.set([Parameter("stale_timeout", Parameter.Type.DOUBLE, 2.0)])  # valid, but armed: a safety row
    assert not res.successful and "stale_timeout" in res.reason and "while armed" in res.reason, res.reason
    res = node.set([Parameter("monitor_rate", Parameter.Type.DOUBLE, 50.0)])  # not a safety row
    assert res.successful, res.reason
    # the namespace moved every topic: the relative contract names resolved under /lab
    node.send([0.01] * 8)
    assert node.node.count_subscribers("/structure/sensors") == 0
    assert node.node.count_publishers("/lab/controller/floor_forces") == 1
    assert node.node.count_publishers("/lab/controller/status") == 1


def test_bad_start_parameter_exit_2(design_file: Path, tmp_path: Path, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)
    out = subprocess.run(["active-controller", "--ros-args", "-p", f"design_file:={design_file}",
                          "-p", "stale_timeout:=1e9"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert "stale_timeout" in out.stderr and "[0.001, 10]" in out.stderr, out.stderr


def _lab_reference(K: object, Y: np.ndarray, rate: float) -> np.ndarray:
    """Story forces of the lab tendons (30 deg, 1 kN pretension, 2 kN limit) from the scipy-discretised design."""
    Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), 1.0 / rate, method="zoh")
    x, out, c = np.zeros(Ad.shape[0]), [], np.cos(np.deg2rad(30.0))
    for y in Y:
        s = np.cumsum((Cd @ x + Dd @ y)[::-1])[::-1]
        out.append((np.clip(1000 + s / (2 * c), 0, 2000) - np.clip(1000 - s / (2 * c), 0, 2000)) * c)
        x = Ad @ x + Bd @ y
    return np.array(out)


@pytest.mark.timeout(90)
def test_lab_1e6_and_1e308_samples_leave_the_next_commands_normal(lab_design: tuple[Path, Controller],
                                                                   tmp_path: Path, ros_domain: int) -> None:
    path, K = lab_design
    rate = 500.0
    n = NamespacedHarness(path, tmp_path, ros_domain, model="lab-5story-si", rate=rate, params={"stale_timeout": 1.0})
    try:
        t = np.arange(80) / rate
        w = 2 * np.pi * 1.5
        Y = np.array([0.01 * np.sin(w * t + 0.1 * i) for i in range(5)]
                     + [0.01 * w * np.cos(w * t + 0.2 * i) for i in range(3)]).T
        glitches = {30: 1e6, 55: 1e308}
        keys = [n.send(list(np.full(8, glitches[k]) if k in glitches else y)) for k, y in enumerate(Y)]
        got = np.array([n.commands[key].effort for key in keys])
        for k in glitches:
            assert not np.any(got[k])
        want = _lab_reference(K, np.delete(Y, list(glitches), axis=0), rate)  # the run without the glitches
        np.testing.assert_allclose(np.delete(got, list(glitches), axis=0), want, rtol=1e-9, atol=1e-9)
        st = n.last_status(lambda v: v.get("count.valid") == str(len(Y) - 2))
        assert st["count.implausible_value"] == "2" and st["faults"] == "2" and st["malformed"] == "0", st
        assert st["state"] == "running" and st["plausibility"] == "on"
    finally:
        assert n.close() == 0, n.read_log()


@pytest.mark.timeout(60)
def test_future_stamped_sample_does_not_blame_the_good_ones(design_file: Path, tmp_path: Path,
                                                            ros_domain: int) -> None:
    # stale_timeout 1 s: the test sends a sample once the previous one is answered, and on a loaded machine that
    # can take longer than the default 5 periods; after a stale period any stamp is taken as a plant restart
    node = NamespacedHarness(design_file, tmp_path, ros_domain, params={"disarm_ramp_s": 0.0, "stale_timeout": 1.0})
    try:
        rng = np.random.default_rng(7)
        for _ in range(10):
            node.send(list(0.01 * rng.standard_normal(8)))
        future = node.send(list(0.01 * rng.standard_normal(8)), stamp_ns=2_000_000_000 * 10**9)
        assert not np.any(node.commands[future].effort)
        good = [node.send(list(0.01 * rng.standard_normal(8))) for _ in range(10)]
        assert all(np.any(node.commands[k].effort) for k in good)
        st = node.last_status(lambda v: v.get("count.valid") == "20")
        assert st["count.stamp_future"] == "1" and st["count.stamp_backwards"] == "0", st
        assert st["count.stale"] == "0", st
    finally:
        assert node.close() == 0, node.read_log()


@pytest.mark.timeout(60)
def test_runtime_sample_rate_must_agree_with_the_measured_rate(node: NamespacedHarness) -> None:
    res = node.set([Parameter("sample_rate", Parameter.Type.DOUBLE, 120.0)])  # nothing measured yet: validated only
    assert res.successful, res.reason
    node.period = 1.0 / 80.0  # the plant really samples at 80 Hz
    for _ in range(30):
        node.send([0.001] * 8)
    st = node.last_status(lambda v: v.get("count.valid") == "30")
    assert float(st["measured_rate"]) == pytest.approx(80.0, rel=1e-6) and "differs" in st["rate_warning"], st
    res = node.set([Parameter("sample_rate", Parameter.Type.DOUBLE, 1000.0)])
    assert not res.successful and "1000 Hz" in res.reason and "80 Hz" in res.reason, res.reason
    res = node.set([Parameter("sample_rate", Parameter.Type.DOUBLE, 85.0)])  # within 20 % of 80 Hz
    assert res.successful, res.reason


@pytest.mark.timeout(60)
def test_monitoring_decimated_and_summary_file_at_exit(design_file: Path, tmp_path: Path, ros_domain: int) -> None:
    summary = tmp_path / "ctl_summary.json"
    n = NamespacedHarness(design_file, tmp_path, ros_domain,
                          params={"monitor_rate": RATE / 5, "summary_file": str(summary), "stale_timeout": 10.0})
    try:
        keys = [n.send([0.001 * k] * 8) for k in range(40)]
        keys.append(n.send([1e6] * 8))  # one implausible sample
        n.spin_until(lambda: len(n.forces) >= 8, 3.0)
        assert set(n.commands) >= set(keys)  # one command per sample
        assert sorted(n.forces) == keys[4::5]  # floor forces for every 5th sample only
        st = n.last_status(lambda v: v.get("samples") == "41")
        assert st["monitor_every"] == "5" and st["commands"] == "41", st
    finally:
        rc = n.close(signal.SIGTERM)
    assert rc == 0, n.read_log()
    data = json.loads(summary.read_text())
    from active_controller.accounting import SUMMARY_KEYS
    assert set(data) == set(SUMMARY_KEYS)
    assert data["samples"] == 41 and data["commands"] == 41 and data["valid"] == 40
    assert data["faults"]["implausible_value"] == 1 and sum(data["faults"].values()) == 1
    lat = data["latency_us"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"] + 1.0 < 1e6
    assert 0 <= data["cpu_percent"] < 400 and data["node"] == "/lab/active_controller"
    assert data["monitor_rate"] == RATE / 5 and data["sample_rate"] == RATE


@pytest.mark.timeout(60)
def test_plausibility_overrides_at_runtime(node: NamespacedHarness) -> None:
    """The plausibility settings change at runtime only while disarmed (safety rows: refused while armed)."""
    assert np.any(node.commands[node.send([0.05] * 8)].effort)  # normalised model: derived limits are huge
    res = node.set([Parameter("position_limit", Parameter.Type.DOUBLE, 0.02)])
    assert not res.successful and "position_limit" in res.reason and "while armed" in res.reason, res.reason
    for name, value in (("plausibility", False), ("anti_windup", "none"), ("fault_reset_samples", 7)):
        typ = Parameter.Type.BOOL if isinstance(value, bool) else (
            Parameter.Type.STRING if isinstance(value, str) else Parameter.Type.INTEGER)
        res = node.set([Parameter(name, typ, value)])
        assert not res.successful and "while armed" in res.reason, (name, res.reason)

    def disarmed() -> None:
        assert node.change_state("deactivate"), node.read_log()
        node.send([0.0] * 8)  # the disarm ramp (disarm_ramp_s 0): zero force from this sample, then shadow

    disarmed()
    res = node.set([Parameter("position_limit", Parameter.Type.DOUBLE, 0.02)])
    assert res.successful, res.reason
    assert node.spin_until(lambda: "floor_1.position 0.02 " in node.read_log(), 3.0)  # the new limits, logged
    res = node.set([Parameter("position_limit", Parameter.Type.DOUBLE, -1.0)])
    assert not res.successful and "position_limit" in res.reason and "derived from the model" in res.reason
    assert node.change_state("activate")
    assert not np.any(node.commands[node.send([0.05] * 8)].effort)
    assert np.any(node.commands[node.send([0.01] * 8)].effort)
    disarmed()
    res = node.set([Parameter("plausibility", Parameter.Type.BOOL, False)])
    assert res.successful, res.reason
    assert node.change_state("activate")
    assert np.any(node.commands[node.send([0.05] * 8)].effort)
    st = node.last_status(lambda v: v.get("plausibility") == "off" and v.get("count.valid") == "5")
    assert st["count.implausible_value"] == "1" and st["plausibility"] == "off", st
