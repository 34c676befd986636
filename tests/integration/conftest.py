"""Process fixtures of the topic-level integration tests.

Every test gets its own ROS domain (a free one, claimed by ``tests/conftest.py``), a private ``ROS_LOG_DIR`` in its
tmp dir and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (:func:`ros_harness.ros_env`).  Nodes are started through
their console scripts (what a user runs), with output captured to a log file (:class:`ros_harness.NodeProcess`);
every started process is stopped (SIGINT, then SIGTERM, then SIGKILL) when the test ends, whatever happened.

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
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from free_running import FreeRunningRuns
from ros_harness import BIN, NodeProcess, ProcessGroup, TopicObserver, free_udp_ports
from ros_harness import ros_env as harness_env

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


@pytest.fixture
def ros_env(tmp_path: Path, ros_domain: int, plant: str) -> dict[str, str]:
    """Environment of every process of the test (the observer node uses the same domain); ``hybrid-testbed``
    runs with the test's plant (``HYBRID_TESTBED_PLANT``)."""
    return harness_env(tmp_path, ros_domain, HYBRID_TESTBED_CACHE=str(tmp_path / "design_cache"),
                       HYBRID_TESTBED_PLANT=plant)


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
def processes(tmp_path: Path, ros_env: dict[str, str], plant: str) -> Iterator[Any]:
    """``start(exe, params=..., args=...)`` starts a node process; all of them are stopped at teardown.  With the
    plant ``bridge``, ``start("structure-sim", params)`` starts ``fake-daq`` + ``testbed-bridge`` instead."""
    group = ProcessGroup(ros_env, tmp_path / "logs")

    def start(exe: str, params: dict[str, Any] | None = None, args: list[str] | None = None,
              name: str | None = None) -> NodeProcess | BridgePlant:
        if exe == "structure-sim" and plant == "bridge":
            assert not args, "structure-sim arguments other than parameters cannot be translated for the bridge"
            tag = name or "structure_sim"
            listen_port, daq_port = free_udp_ports(2)
            bridge_params, daq_args = bridge_plant_args(params or {}, tmp_path / "plant" / tag, listen_port,
                                                        daq_port)
            bridge = group.start("testbed-bridge", bridge_params, name=f"{tag}.bridge")
            return BridgePlant(bridge, group.start("fake-daq", args=daq_args, name=f"{tag}.fake_daq"))
        return group.start(exe, params, args or (), name)

    start.started = group.started  # type: ignore[attr-defined]
    with group:
        yield start


@pytest.fixture
def observer(ros_domain: int) -> Iterator[TopicObserver]:
    """The test's observer node (:class:`ros_harness.TopicObserver`) on the test's domain."""
    with TopicObserver(ros_domain, "integration_observer") as obs:
        yield obs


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


@pytest.fixture(scope="session")
def free_running_runs(tmp_path_factory: pytest.TempPathFactory, lab_active_design: Path) -> FreeRunningRuns:
    """The shared free-running launcher runs (:class:`FreeRunningRuns`), one per plant, each run once."""
    return FreeRunningRuns(tmp_path_factory.mktemp("free_running"), lab_active_design)


@pytest.fixture
def free_running_run(free_running_runs: FreeRunningRuns, plant: str) -> tuple[subprocess.CompletedProcess, Path]:
    """(the launcher's completed process, its ``--out`` directory) of the shared free-running run with the test's
    plant (``HYBRID_IT_PLANT``; each plant for a test naming ``plant`` itself)."""
    return free_running_runs.get(plant)

