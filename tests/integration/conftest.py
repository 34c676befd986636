"""Process fixtures of the topic-level integration tests.

Every test gets its own ROS domain (191..230, unique within the session, in collection order), a private
``ROS_LOG_DIR`` in its tmp dir and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.  Nodes are started through their
console scripts (what a user runs), with output captured to a log file; every started process is stopped
(SIGINT, then SIGKILL) when the test ends, whatever happened.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

DOMAIN_FIRST, DOMAIN_LAST = 191, 230
BIN = Path(sys.executable).parent


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "integration: starts real ROS 2 node processes (tests/integration)")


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
def ros_env(tmp_path: Path, ros_domain: int) -> dict[str, str]:
    """Environment of every process of the test (and set in this process for the observer node)."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(ros_domain), ROS_LOG_DIR=str(tmp_path / "ros_log"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               HYBRID_TESTBED_CACHE=str(tmp_path / "design_cache"))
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


@pytest.fixture
def processes(tmp_path: Path, ros_env: dict[str, str]):  # noqa: ANN201
    """``start(exe, params=..., args=...)`` starts a node process; all of them are stopped at teardown."""
    started: list[NodeProcess] = []

    def start(exe: str, params: dict[str, Any] | None = None, args: list[str] | None = None,
              name: str | None = None) -> NodeProcess:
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
