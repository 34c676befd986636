"""Process fixtures of the topic-level integration tests.

Every test gets its own ROS domain (191..230, unique within the session, in collection order), a private
``ROS_LOG_DIR`` in its tmp dir and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.  Nodes are started through their
console scripts (what a user runs), with output captured to a log file; every started process is stopped
(SIGINT, then SIGKILL) when the test ends, whatever happened.

**Plant selection.**  The plant side is either ``sim`` (the ``structure-sim`` node) or ``bridge`` (``fake-daq``, a
simulated building behind the UDP DAQ protocol, with ``testbed-bridge`` in front of it: docs/daq_protocol.md).
The tests start the plant as they always did -- ``processes("structure-sim", params)`` or ``hybrid-testbed`` with
``ros_env`` -- and the fixtures pick the implementation:

* ``processes("structure-sim", params)`` with plant ``bridge`` starts ``fake-daq`` and ``testbed-bridge`` on free
  loopback UDP ports instead, translating the sim's parameters (same model, p, ground motion, rate, timing);
* ``ros_env`` carries ``HYBRID_TESTBED_PLANT`` (``hybrid-testbed``'s plant) for launcher runs.

A test that names ``plant`` (or ``plant_node``) in its arguments runs for both plants; every other test runs for
the plant of the environment variable ``HYBRID_IT_PLANT`` (``sim`` by default), which also restricts the
parametrised tests to that one plant (``HYBRID_IT_PLANT=bridge pytest tests/integration``: everything against the
bridge).  Tests marked ``sim_only`` (they use the sim's own interfaces, e.g. its ``p.*`` parameters) are skipped
for the bridge.
"""

from __future__ import annotations

import inspect
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hybrid_testbed.launcher import free_udp_ports as launcher_free_udp_ports

DOMAIN_FIRST, DOMAIN_LAST = 191, 230
BIN = Path(sys.executable).parent
PLANTS = ("sim", "bridge")
PLANT_ENV = "HYBRID_IT_PLANT"
PLANT_NODES = {"sim": "structure_sim", "bridge": "testbed_bridge"}


def env_plants() -> tuple[str, ...]:
    """Plants selected by ``HYBRID_IT_PLANT`` (unset or empty: both for parametrised tests)."""
    value = os.environ.get(PLANT_ENV, "").strip()
    if not value:
        return PLANTS
    if value not in PLANTS:
        raise pytest.UsageError(f"{PLANT_ENV}: must be sim or bridge, got {value!r}")
    return (value,)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "integration: starts real ROS 2 node processes (tests/integration)")
    config.addinivalue_line("markers", "sim_only: uses interfaces only the structure-sim plant has (skipped for the "
                                       "bridge)")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Tests naming ``plant``/``plant_node`` themselves run for every selected plant."""
    own = set(inspect.signature(metafunc.function).parameters)
    if own & {"plant", "plant_node"} and Path(__file__).parent in Path(str(metafunc.definition.fspath)).parents:
        metafunc.parametrize("plant", env_plants())


@pytest.fixture
def plant() -> str:
    """The plant of a test that is not parametrised over plants: ``HYBRID_IT_PLANT``, default ``sim``."""
    plants = env_plants()
    return plants[0] if len(plants) == 1 else "sim"


@pytest.fixture
def plant_node(plant: str) -> str:
    """ROS node name of the plant: ``structure_sim`` or ``testbed_bridge``."""
    return PLANT_NODES[plant]


@pytest.fixture(autouse=True)
def _skip_sim_only(request: pytest.FixtureRequest) -> None:
    if request.node.get_closest_marker("sim_only") and "plant" in request.fixturenames:
        if request.getfixturevalue("plant") != "sim":
            pytest.skip("uses the structure-sim node's own interfaces")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    n = 0
    for item in items:
        if here in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.integration)
            item.user_properties.append(("ros_domain", DOMAIN_FIRST + n))
            n += 1
    if n > DOMAIN_LAST - DOMAIN_FIRST + 1:
        raise pytest.UsageError(f"more integration tests ({n}) than ROS domains {DOMAIN_FIRST}..{DOMAIN_LAST}")


@pytest.fixture
def ros_domain(request: pytest.FixtureRequest) -> int:
    for key, value in request.node.user_properties:
        if key == "ros_domain":
            return int(value)
    raise RuntimeError("no ROS domain assigned (test outside tests/integration?)")


@pytest.fixture
def ros_env(tmp_path: Path, ros_domain: int, plant: str) -> dict[str, str]:
    """Environment of every process of the test (and set in this process for the observer node); ``hybrid-testbed``
    runs with the test's plant (``HYBRID_TESTBED_PLANT``)."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(ros_domain), ROS_LOG_DIR=str(tmp_path / "ros_log"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               HYBRID_TESTBED_CACHE=str(tmp_path / "design_cache"), HYBRID_TESTBED_PLANT=plant)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def _param(key: str, value: Any) -> str:
    if isinstance(value, bool):
        return f"{key}:={'true' if value else 'false'}"
    if isinstance(value, float):
        return f"{key}:={value!r}"
    return f"{key}:={value}"


class NodeProcess:
    """A console-script process (``structure-sim``, ``active-controller``, ``hybrid-design-node``, ...)."""

    def __init__(self, exe: str, env: dict[str, str], log_dir: Path, params: dict[str, Any] | None = None,
                 args: list[str] | None = None, name: str | None = None) -> None:
        self.name = name or exe
        self.argv = [str(BIN / exe)] + list(args or [])
        if params:
            self.argv.append("--ros-args")
            for k, v in params.items():
                self.argv += ["-p", _param(k, v)]
        log_dir.mkdir(parents=True, exist_ok=True)
        i = 0
        while (log_dir / f"{self.name}.{i}.log").exists():
            i += 1
        self.log_path = log_dir / f"{self.name}.{i}.log"
        self._log = self.log_path.open("w")
        self.proc = subprocess.Popen(self.argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (default SIGINT), wait ``timeout`` s, SIGKILL if still running; returns the exit code."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
            except ProcessLookupError:
                pass
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def kill(self) -> int:
        return self.stop(signal.SIGKILL, timeout=5.0)


free_udp_ports = launcher_free_udp_ports  # one implementation: hybrid_testbed.launcher


#: structure-sim parameters -> fake-daq options (same meaning, docs/daq_protocol.md "Fake DAQ options")
_DAQ_OPTIONS = {"sample_rate": "--sample-rate", "ground_motion": "--ground-motion", "component": "--component",
                "ground_motion_file": "--ground-motion-file", "file_units": "--file-units", "pga": "--pga",
                "pga_g": "--pga-g", "time_scale": "--time-scale", "duration": "--duration", "seed": "--seed",
                "sine_amplitude": "--sine-amplitude", "sine_frequency": "--sine-frequency",
                "kt_omega_g": "--kt-omega-g", "kt_zeta_g": "--kt-zeta-g", "kt_intensity": "--kt-intensity",
                "real_time_factor": "--real-time-factor", "lockstep_timeout": "--lockstep-timeout",
                "wait_timeout": "--wait-timeout"}


def bridge_plant_args(sim_params: dict[str, Any], work: Path, listen_port: int, daq_port: int
                      ) -> tuple[dict[str, Any], list[str]]:
    """(testbed-bridge parameters, fake-daq arguments) for the run ``structure-sim`` would do with ``sim_params``."""
    import yaml
    from hybrid_common.design_io import load_design
    from hybrid_common.model import load_model

    prm = dict(sim_params)
    design_file, model_name = str(prm.pop("design_file", "")), str(prm.pop("model", ""))
    if design_file:
        design = load_design(design_file)
        model, p = design.model, design.model.p_to_dict(design.p)
    else:
        model = load_model(model_name or "lu-skelton-5story")
        p = {name: 0.0 for name in model.device_names}
    for key in [k for k in prm if k.startswith("p.")]:
        p[key[2:]] = float(prm.pop(key))
    work.mkdir(parents=True, exist_ok=True)
    model_path = work / "fake_daq_model.yaml"
    model_path.write_text(yaml.safe_dump(model.to_dict(), sort_keys=False))
    rate = float(prm.get("sample_rate", 500.0)) or 500.0
    lockstep = bool(prm.pop("lockstep", False))
    clock = "sim" if lockstep else str(prm.pop("clock", "wall"))
    prm.pop("clock", None)
    exit_on_end = bool(prm.pop("exit_on_end", False))
    wait_for = int(prm.pop("wait_for_subscribers", 1))
    prm.setdefault("wait_timeout", 10.0)  # the sim's default: start anyway after 10 s
    no_wait = float(prm["wait_timeout"]) <= 0  # the sim starts at once; fake-daq's 0 would mean "forever"
    if no_wait:
        prm.pop("wait_timeout")
    bridge = {"model" if not design_file else "design_file": design_file or str(model_path), "sample_rate": rate,
              "listen_host": "127.0.0.1", "listen_port": listen_port, "daq_host": "127.0.0.1", "daq_port": daq_port,
              "clock": clock, "lockstep": lockstep, "wait_for_subscribers": wait_for}
    if lockstep:  # a lock-step DAQ is silent while it waits: not stale before a lock-step timeout
        bridge["stale_periods"] = max(5.0, float(prm.get("lockstep_timeout", 1.0)) * rate)
    daq = ["--model", str(model_path), "--host", "127.0.0.1", "--port", str(daq_port), "--bridge-host", "127.0.0.1",
           "--bridge-port", str(listen_port)]
    for name, value in p.items():
        daq += ["--p", f"{name}={float(value)!r}"]
    if "lockstep_timeout" not in prm:
        prm["lockstep_timeout"] = 1.0  # the sim's default
    unknown = sorted(set(prm) - set(_DAQ_OPTIONS))
    if unknown:
        raise ValueError(f"structure-sim parameters {unknown} have no fake-daq equivalent (tests/integration)")
    for key, value in prm.items():
        daq += [_DAQ_OPTIONS[key], str(value)]
    if lockstep:
        daq.append("--lockstep")
    if exit_on_end:
        daq.append("--exit-on-end")
    if no_wait:
        daq.append("--no-wait-for-bridge")
    return bridge, daq


class BridgePlant:
    """The plant ``bridge``: ``fake-daq`` behind ``testbed-bridge``, with the interface of a :class:`NodeProcess`
    (``alive`` = both running, ``output`` = both logs, ``stop``/``kill`` both: the DAQ first)."""

    def __init__(self, bridge: NodeProcess, daq: NodeProcess) -> None:
        self.name, self.bridge, self.daq = f"{bridge.name}+{daq.name}", bridge, daq

    @property
    def pid(self) -> int:
        return self.bridge.pid

    def alive(self) -> bool:
        return self.bridge.alive() and self.daq.alive()

    def output(self) -> str:
        return f"--- {self.bridge.name} ---\n{self.bridge.output()}\n--- {self.daq.name} ---\n{self.daq.output()}"

    def wait(self, timeout: float) -> int | None:
        """Waits for the fake DAQ (it ends the record with ``exit_on_end``); then the bridge's code is returned
        once it is stopped (``stop``)."""
        return self.daq.wait(timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        rc_daq = self.daq.stop(sig, timeout)
        rc_bridge = self.bridge.stop(sig, timeout)
        return rc_bridge if rc_bridge != 0 else rc_daq

    def kill(self) -> int:
        return self.stop(signal.SIGKILL, timeout=5.0)


@pytest.fixture
def processes(tmp_path: Path, ros_env: dict[str, str], plant: str):  # noqa: ANN201
    """``start(exe, params=..., args=...)`` starts a node process; all of them are stopped at teardown.  With the
    plant ``bridge``, ``start("structure-sim", params)`` starts ``fake-daq`` + ``testbed-bridge`` instead."""
    started: list[NodeProcess] = []

    def start(exe: str, params: dict[str, Any] | None = None, args: list[str] | None = None,
              name: str | None = None) -> NodeProcess | BridgePlant:
        if exe == "structure-sim" and plant == "bridge":
            assert not args, "structure-sim arguments other than parameters cannot be translated for the bridge"
            tag = name or "structure_sim"
            listen_port, daq_port = free_udp_ports(2)
            bridge_params, daq_args = bridge_plant_args(params or {}, tmp_path / "plant" / tag, listen_port,
                                                        daq_port)
            bridge = NodeProcess("testbed-bridge", ros_env, tmp_path / "logs", bridge_params, name=f"{tag}.bridge")
            started.append(bridge)
            daq = NodeProcess("fake-daq", ros_env, tmp_path / "logs", args=daq_args, name=f"{tag}.fake_daq")
            started.append(daq)
            return BridgePlant(bridge, daq)
        p = NodeProcess(exe, ros_env, tmp_path / "logs", params, args, name)
        started.append(p)
        return p

    start.started = started  # type: ignore[attr-defined]
    try:
        yield start
    finally:
        for p in reversed(started):
            p.stop()


class Observer:
    """A test node in its own rclpy context on the test's domain, with a SingleThreadedExecutor."""

    def __init__(self, domain: int, name: str = "integration_observer") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(cond())

    def call(self, future: Any, timeout: float = 10.0) -> Any:
        self.spin_until(future.done, timeout)
        assert future.done(), "service call not answered"
        return future.result()

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def observer(ros_env: dict[str, str], ros_domain: int):  # noqa: ANN201
    obs = Observer(ros_domain)
    try:
        yield obs
    finally:
        obs.close()


def _design(out: Path, *args: str) -> Path:
    r = subprocess.run([str(BIN / "hybrid-design"), "--model", "lab-5story-si", *args, "--out", str(out),
                        "--no-plots", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="session")
def lab_active_design(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``hybrid-design --model lab-5story-si --mode active --gamma1 5`` (feasible: the smallest reachable value is
    2.236); p = 0, a 10-state controller."""
    return _design(tmp_path_factory.mktemp("design") / "lab_active_g5.yaml", "--mode", "active", "--gamma1", "5")


@pytest.fixture(scope="session")
def lab_active_design_b(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A second, different controller (``--gamma1 20``) for switching tests."""
    return _design(tmp_path_factory.mktemp("design") / "lab_active_g20.yaml", "--mode", "active", "--gamma1", "20")


@pytest.fixture(scope="session")
def lab_hybrid_design(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``hybrid-design --model lab-5story-si --mode hybrid --gamma1 5``: nonzero p (story-1 damper) and a K."""
    return _design(tmp_path_factory.mktemp("design") / "lab_hybrid_g5.yaml", "--mode", "hybrid", "--gamma1", "5")
