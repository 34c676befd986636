"""Managed lifecycle through the real ``~/change_state`` / ``~/get_state`` services of real node processes.

* ``active-controller`` started unconfigured (``autostart:=false``): no topics before configure; inactive, every
  sample is answered with zero force on ``actuators/command`` while ``controller/shadow_command`` carries what the
  law would command; activated, the commands are the law's; deactivated, the command is the shadow times
  ``1 - j / N`` (``N = disarm_ramp_s * rate``), then zero.  Expected values are independent of the core: the
  design discretised with ``scipy.signal.cont2discrete`` and stepped by hand, the brace story forces summed from
  the roof down, the ramp factor computed here.
* ``hybrid-design-node`` started unconfigured: nothing loaded or published until configure.
* ``structure-sim`` in lock-step, driven by this test as its controller with a constant command: the force in its
  full-rate record is zero before activation, the command while active, and after deactivation the command times
  the same linear ramp, sample by sample.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ssig
from diagnostic_msgs.msg import DiagnosticArray
from hybrid_common.design_io import controller_to_dict, save_design
from hybrid_common.model import load_model
from hybrid_common.plant import build_plant, standard_plant
from hybrid_design.synthesis import solve_step_a
from lifecycle_msgs.srv import ChangeState, GetState
from ros_harness import NodeProcess, TopicObserver, ros_env
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hybrid_common import contract

MODEL = "lu-skelton-5story"
RATE = 100.0
RAMP_S = 0.1
N_RAMP = 10  # RAMP_S * RATE samples, computed by hand


@pytest.fixture(scope="module")
def design(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201 - (path, K)
    model = load_model(MODEL)
    p = np.zeros(len(model.devices))
    K = solve_step_a(standard_plant(build_plant(model), p), 10.0).controller
    summary = {"model": MODEL, "mode": "active", "gamma1": 10.0, "design_id": "life-test", "p": model.p_to_dict(p),
               "controller": controller_to_dict(K, model.sensor_names, model.input_names)}
    path = tmp_path_factory.mktemp("design") / "design.yaml"
    save_design(path, summary, model)
    return path, K


def ramp(j: int) -> float:
    """The disarm ramp's factor at the j-th sample after the disarm (j = 1, 2, ...), by hand."""
    return max(0.0, 1.0 - j / N_RAMP)


class Lifecycle:
    """The standard lifecycle services of one node, called from the observer's node."""

    def __init__(self, obs: TopicObserver, node: str) -> None:
        self.obs = obs
        self.change_cli = obs.node.create_client(ChangeState, f"{node}/change_state")
        self.get_cli = obs.node.create_client(GetState, f"{node}/get_state")
        assert obs.spin_until(lambda: self.change_cli.service_is_ready() and self.get_cli.service_is_ready(), 60.0)

    def _call(self, cli, req):  # noqa: ANN001, ANN202
        fut = cli.call_async(req)
        assert self.obs.spin_until(fut.done, 10.0), "lifecycle service call timed out"
        return fut.result()

    def change(self, label: str) -> bool:
        req = ChangeState.Request()
        req.transition.label = label
        return bool(self._call(self.change_cli, req).success)

    def state(self) -> str:
        return self._call(self.get_cli, GetState.Request()).current_state.label


def _key(m: JointState) -> tuple[int, int]:
    return (m.header.stamp.sec, m.header.stamp.nanosec)


@pytest.mark.timeout(120)
def test_controller_shadow_arm_and_disarm_ramp_through_the_services(design, tmp_path: Path, ros_domain: int) -> None:
    design_file, K = design
    summary_file = tmp_path / "controller.summary.json"
    proc = NodeProcess("active-controller", ros_env(tmp_path, ros_domain), tmp_path, name="controller",
                       params={"design_file": str(design_file), "sample_rate": RATE, "stale_timeout": 10.0,
                               "autostart": False, "disarm_ramp_s": RAMP_S, "summary_file": str(summary_file)})
    obs = TopicObserver(ros_domain, "lifecycle_tester")
    try:
        lc = Lifecycle(obs, "/active_controller")
        assert lc.state() == "unconfigured"
        assert obs.node.count_publishers("/actuators/command") == 0  # nothing before configure
        assert lc.change("configure"), proc.output()
        assert lc.state() == "inactive"

        commands: dict[tuple[int, int], JointState] = {}
        shadow: dict[tuple[int, int], JointState] = {}
        obs.subscribe("/actuators/command", JointState, lambda m: commands.__setitem__(_key(m), m))
        obs.subscribe("/controller/shadow_command", JointState, lambda m: shadow.__setitem__(_key(m), m))
        status = obs.subscribe("/controller/status", DiagnosticArray)
        pub = obs.publisher("/structure/sensors", JointState)
        assert obs.spin_until(lambda: obs.matched(["/actuators/command", "/controller/shadow_command"],
                                                  ["/structure/sensors"]), 20.0), proc.output()
        obs.spin_for(0.3)

        names = load_model(MODEL).sensor_names
        Ad, Bd, Cd, Dd, _ = ssig.cont2discrete((K.Ac, K.Bc, K.Cc, K.Dc), 1.0 / RATE, method="zoh")
        x = np.zeros(K.Ac.shape[0])
        rng = np.random.default_rng(7)
        k = 0

        def send() -> tuple[np.ndarray, tuple[int, int]]:
            """One sample; returns the law's story forces by hand (braces: floor forces summed from the roof
            down) and its stamp, once its command is in."""
            nonlocal x, k
            y = rng.normal(scale=0.01, size=len(names))
            u = Cd @ x + Dd @ y
            x = Ad @ x + Bd @ y
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(1000 * 10**9 + round(k * 1e9 / RATE), 10**9)
            msg.name = list(names)
            msg.position = y.tolist()
            k += 1
            key = _key(msg)
            pub.publish(msg)
            assert obs.spin_until(lambda: key in commands, 5.0), proc.output()
            return np.cumsum(u[::-1])[::-1], key

        def mode() -> str:
            obs.spin_until(lambda: False, 1.2)  # one status period
            return {kv.key: kv.value for kv in status[-1].status[0].values}["mode"]

        # inactive: shadow; the command carries zero force, the shadow topic the law's would-be command
        for _ in range(5):
            s, key = send()
            assert obs.spin_until(lambda key=key: key in shadow, 5.0)
            assert np.all(np.array(commands[key].effort) == 0.0)
            np.testing.assert_allclose(shadow[key].effort, s, rtol=1e-9, atol=1e-12 * np.abs(s).max())
        assert mode() == "shadow"

        assert lc.change("activate") and lc.state() == "active"
        for _ in range(5):  # armed: the law's command (its state ran on in shadow, bumpless)
            s, key = send()
            np.testing.assert_allclose(commands[key].effort, s, rtol=1e-9, atol=1e-12 * np.abs(s).max())
        obs.spin_for(0.2)
        assert not any(key in shadow for key in list(commands)[5:])  # no shadow while armed
        assert mode() == "armed"

        assert lc.change("deactivate") and lc.state() == "inactive"
        for j in range(1, N_RAMP + 4):  # the ramp: command = shadow x (1 - j / N), zero from the N-th on
            s, key = send()
            assert obs.spin_until(lambda key=key: key in shadow, 5.0)
            np.testing.assert_allclose(shadow[key].effort, s, rtol=1e-9, atol=1e-12 * np.abs(s).max())
            np.testing.assert_allclose(commands[key].effort, s * ramp(j), rtol=1e-9, atol=1e-12 * np.abs(s).max())
            if j >= N_RAMP:
                assert np.all(np.array(commands[key].effort) == 0.0)
        assert mode() == "shadow"
        assert not lc.change("cleanup") and lc.state() == "inactive"  # refused: restart to load another design
    finally:
        obs.close()
        rc = proc.stop()
    assert rc == 0, proc.output()
    data = json.loads(summary_file.read_text())
    assert data["armed_at_input"] == 5 and data["disarmed_at_input"] == 10 and data["mode"] == "shadow", data


@pytest.mark.timeout(120)
def test_sim_applies_commands_only_while_active_and_ramps_them_out(design, tmp_path: Path, ros_domain: int) -> None:
    design_file, _ = design
    n = 40
    record_file, summary_file = tmp_path / "sim.record.npz", tmp_path / "sim.summary.json"
    proc = NodeProcess("structure-sim", ros_env(tmp_path, ros_domain), tmp_path, name="sim",
                       params={"design_file": str(design_file), "sample_rate": RATE, "ground_motion": "sine",
                               "sine_amplitude": 0.1, "sine_frequency": 1.0, "duration": (n - 1) / RATE,
                               "lockstep": True, "lockstep_timeout": 30.0, "autostart": False,
                               "disarm_ramp_s": RAMP_S, "record_file": str(record_file),
                               "summary_file": str(summary_file), "exit_on_end": True})
    obs = TopicObserver(ros_domain, "lifecycle_tester")
    model = load_model(MODEL)
    actuators = [a.name for a in model.actuators]
    force = 0.01 * np.arange(1, len(actuators) + 1)
    try:
        lc = Lifecycle(obs, "/structure_sim")
        assert lc.state() == "unconfigured"
        assert lc.change("configure") and lc.state() == "inactive", proc.output()
        samples: list[JointState] = []
        obs.subscribe("/structure/sensors", JointState, samples.append)
        cmd_pub = obs.publisher("/actuators/command", JointState)
        answered, seen, last = 0, 0, None  # distinct samples answered; messages handled; the last one's stamp
        deadline = time.monotonic() + 90.0
        while answered < n and time.monotonic() < deadline:
            if len(samples) <= seen:
                obs.spin_once(0.01)
                continue
            msg = samples[seen]
            seen += 1
            repeat = msg.header.stamp == last  # the start handshake's copy of sample 0: answered again, no new sample
            if not repeat and answered == 10:
                assert lc.change("activate"), proc.output()
            if not repeat and answered == 20:
                assert lc.change("deactivate"), proc.output()
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name = actuators
            cmd.effort = force.tolist()
            cmd_pub.publish(cmd)
            if not repeat:
                answered, last = answered + 1, msg.header.stamp
        assert answered == n, proc.output()
        assert proc.wait(20.0) == 0, proc.output()  # exit_on_end
    finally:
        obs.close()
        proc.stop()
    rec = np.load(record_file)
    assert rec["force"].shape == (n, len(actuators))
    for k in range(n):  # by hand: zero inactive, the command active, the ramp after the disarm at sample 20
        factor = 0.0 if k < 10 else 1.0 if k < 20 else ramp(k - 19)
        np.testing.assert_allclose(rec["force"][k], force * factor, rtol=1e-12, atol=1e-15, err_msg=f"sample {k}")
    arming = json.loads(summary_file.read_text())["arming"]
    assert arming == {"mode": "shadow", "armed_at_sample": 10, "disarmed_at_sample": 20}, arming


@pytest.mark.timeout(120)
def test_design_node_loads_its_design_in_configure(design, tmp_path: Path, ros_domain: int) -> None:
    design_file, _ = design
    proc = NodeProcess("hybrid-design-node", ros_env(tmp_path, ros_domain), tmp_path, name="design",
                       params={"design_file": str(design_file), "autostart": False, "push_to_sim": "''",
                               "push_to_controller": "''"})  # '': no push
    obs = TopicObserver(ros_domain, "lifecycle_tester")
    try:
        lc = Lifecycle(obs, "/hybrid_design")
        ids = obs.subscribe("/" + contract.DESIGN_ID, String, qos=contract.latched_qos())
        obs.spin_for(1.0)
        assert lc.state() == "unconfigured" and not ids  # constructed: nothing loaded, nothing published
        assert lc.change("configure") and lc.state() == "inactive", proc.output()
        assert obs.spin_until(lambda: bool(ids), 10.0), proc.output()
        assert ids[-1].data == "life-test"
    finally:
        obs.close()
        rc = proc.stop()
    assert rc == 0, proc.output()
