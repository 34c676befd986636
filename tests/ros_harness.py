"""The one test harness for ROS processes and topic observers (unit, integration, conformance tests, benchmarks).

* :func:`claim_domain` / :class:`DomainClaim`: a random ``ROS_DOMAIN_ID`` (1..232: RTPS port arithmetic allows no
  id above 232) that no UDP socket on this machine uses and that no other harness user holds (a lock file per
  domain, released with the claim or the process);
* :func:`ros_env`: the environment of every child process: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` with the
  suite's loopback-only Fast DDS profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, ``FASTDDS_DEFAULT_PROFILES_FILE``), the
  domain, ``ROS_LOG_DIR`` in the test's tmp dir, the console scripts (beside ``sys.executable``) first on
  ``PATH``, ``MPLBACKEND=Agg``, unbuffered Python output; the rest of ``os.environ`` unchanged;
* :class:`NodeProcess`: a console script (``structure-sim`` ...) with ``--ros-args``, output to a log file, stopped
  with SIGINT, then SIGTERM, then SIGKILL; :class:`ProcessGroup`: processes stopped together, last started first;
* :class:`TopicObserver`: an rclpy node in the test process (own context, the test's domain, a
  SingleThreadedExecutor) that records topics, publishes, waits for graph matching and for predicates, calls
  services and reads/sets other nodes' parameters.

Tests import it directly (``tests/conftest.py`` puts ``tests/`` on ``sys.path``); benchmarks put the repository's
``tests/`` directory on ``sys.path`` first.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

#: Directory of the interpreter running the tests: the project's console scripts live there.
BIN = Path(sys.executable).parent
#: Highest usable ROS domain id (RTPS: port 7400 + 250 * id + offsets must stay below 65536).
DOMAIN_MAX = 232
_PORT_BASE, _DOMAIN_GAIN = 7400, 250
_LOCK_DIR = Path(tempfile.gettempdir()) / "ros_harness_domains"


# -- domains and environment ------------------------------------------------------------------------------------
def _bound_udp_ports() -> set[int]:
    """Local ports of every UDP socket on this machine (``/proc/net/udp{,6}``)."""
    ports: set[int] = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        with contextlib.suppress(OSError):
            for line in Path(table).read_text().splitlines()[1:]:
                fields = line.split()
                if len(fields) > 1:
                    ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def domain_in_use(domain: int, bound: set[int] | None = None) -> bool:
    """Whether a UDP socket is bound in the RTPS port block of ``domain`` (7400 + 250 * id ... + 249)."""
    first = _PORT_BASE + _DOMAIN_GAIN * domain
    ports = _bound_udp_ports() if bound is None else bound
    return any(first <= p < first + _DOMAIN_GAIN for p in ports)


class DomainClaim:
    """A ROS domain held for one test: free of sockets when claimed, locked against other harness users."""

    def __init__(self, first: int = 1, last: int = DOMAIN_MAX, rng: random.Random | None = None) -> None:
        if not 0 <= first <= last <= DOMAIN_MAX:
            raise ValueError(f"domain range {first}..{last}: must lie within 0..{DOMAIN_MAX}")
        _LOCK_DIR.mkdir(parents=True, exist_ok=True)
        candidates = list(range(first, last + 1))
        (rng or random.SystemRandom()).shuffle(candidates)
        bound = _bound_udp_ports()
        for domain in candidates:
            if domain_in_use(domain, bound):
                continue
            fd = os.open(_LOCK_DIR / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.id, self._fd = domain, fd
            return
        raise RuntimeError(f"no free ROS domain in {first}..{last}")

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the lock
            self._fd = None

    def __enter__(self) -> int:
        return self.id

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim_domain(first: int = 1, last: int = DOMAIN_MAX) -> DomainClaim:
    """A random free domain in ``first..last`` (use as ``with claim_domain() as domain:``)."""
    return DomainClaim(first, last)


def free_udp_ports(n: int) -> list[int]:
    """``n`` free loopback UDP ports (the one implementation: ``hybrid_testbed.launcher``, imported when needed)."""
    from hybrid_testbed.launcher import free_udp_ports as launcher_free_udp_ports

    return launcher_free_udp_ports(n)


def free_tcp_port() -> int:
    """A loopback TCP port the kernel had free a moment ago (for a server the test starts: a live feed, a page)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_stderr(proc: subprocess.Popen, pattern: str, timeout: float) -> tuple[str, re.Match | None]:
    """Read ``proc``'s stderr (text mode) line by line until ``pattern`` matches what was read, the process ends
    or ``timeout`` s pass: (the text read, the match or None)."""
    text, end = "", time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        text += line
        m = re.search(pattern, text)
        if m:
            return text, m
    return text, None


def udp_socket(blocking: bool = False) -> socket.socket:
    """A loopback UDP socket on a free port: the test's end of the DAQ protocol (a DAQ, or a bridge)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(blocking)
    return s


def drain_frames(sock: socket.socket, key: bytes | None = None) -> list[Any]:
    """Every datagram waiting on the non-blocking ``sock``, decoded (``structure_sim.daq_codec.decode``; ``key``:
    the link's shared key, when it is authenticated)."""
    from structure_sim.daq_codec import decode

    frames = []
    while True:
        try:
            frames.append(decode(sock.recv(65535), key))
        except BlockingIOError:
            return frames


def use_localhost_discovery() -> None:
    """The test process' own nodes discover on loopback only, with the suite's loopback-only Fast DDS profile
    (read by ``rclpy.init``; :func:`hybrid_common.dds_profile.apply_profile`)."""
    from hybrid_common.dds_profile import apply_profile

    apply_profile(os.environ, "LOCALHOST")


def ros_env(tmp: Path, domain: int, **extra: str) -> dict[str, str]:
    """Environment of a child process of the test: ``os.environ`` plus the ROS test settings and ``extra``."""
    env = dict(os.environ)
    path = env.get("PATH", "")
    if str(BIN) not in path.split(os.pathsep):
        path = str(BIN) + (os.pathsep + path if path else "")
    env.update(ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=str(Path(tmp) / "ros_log"), PATH=path, MPLBACKEND="Agg",
               PYTHONUNBUFFERED="1")
    from hybrid_common.dds_profile import apply_profile

    apply_profile(env, "LOCALHOST")  # ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the loopback-only profile
    env.update(extra)
    return env


# -- processes --------------------------------------------------------------------------------------------------
def ros_param(key: str, value: Any) -> str:
    """One ``-p`` argument: ``key:=value`` (bools as ``true``/``false``, floats with full precision)."""
    if isinstance(value, bool):
        return f"{key}:={'true' if value else 'false'}"
    if isinstance(value, float):
        return f"{key}:={value!r}"
    return f"{key}:={value}"


def ros_args(params: Mapping[str, Any] | None = None, remap: Iterable[str] = ()) -> list[str]:
    """``--ros-args -p k:=v ... -r from:=to ...`` (empty without parameters and remaps)."""
    out: list[str] = []
    for key, value in (params or {}).items():
        out += ["-p", ros_param(key, value)]
    for rule in remap:
        out += ["-r", rule]
    return ["--ros-args", *out] if out else []


def executable(exe: str) -> str:
    """A console script's path (beside ``sys.executable``), or ``exe`` itself when it is a path."""
    return exe if os.sep in exe else str(BIN / exe)


class Result(NamedTuple):
    """How a process ended: exit code (negative: killed by that signal) and the end of its log."""

    code: int
    tail: str


class NodeProcess:
    """A node process (console script ``exe`` with ``args``, then ``--ros-args`` from ``params``/``remap``) in its own
    session, stdout and stderr to ``log_dir/<name>.<i>.log``.  With ``setpriv`` on the machine the child gets SIGTERM
    when the test process dies without stopping it."""

    def __init__(self, exe: str, env: Mapping[str, str], log_dir: Path, params: Mapping[str, Any] | None = None,
                 args: Iterable[str] = (), name: str | None = None, remap: Iterable[str] = ()) -> None:
        self.name = name or Path(exe).name
        self.argv = [executable(exe), *args, *ros_args(params, remap)]
        log_dir = Path(log_dir)
        log_dir.mkdir(parents=True, exist_ok=True)
        i = 0
        while (log_dir / f"{self.name}.{i}.log").exists():
            i += 1
        self.log_path = log_dir / f"{self.name}.{i}.log"
        self._log = self.log_path.open("w")
        setpriv = shutil.which("setpriv")
        prefix = [setpriv, "--pdeathsig", "SIGTERM", "--"] if setpriv else []
        self.proc = subprocess.Popen(prefix + self.argv, env=dict(env), stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        """The log so far (stdout and stderr)."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def tail(self, lines: int = 40) -> str:
        return "\n".join(self.output().splitlines()[-lines:])

    def send(self, sig: int) -> None:
        """Send ``sig`` if the process still runs."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        """The exit code, or ``None`` if the process still runs after ``timeout`` s."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (after SIGCONT, in case it was stopped), wait ``timeout`` s; then SIGTERM (5 s), then SIGKILL.
        Returns the exit code (negative: the signal that ended it).  A process that already ended is only reaped."""
        if self.proc.poll() is None:
            self.send(signal.SIGCONT)
            for s, wait_s in ((sig, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                if sig == signal.SIGKILL and s != signal.SIGKILL:
                    continue
                self.send(s)
                if self.wait(wait_s) is not None:
                    break
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def kill(self) -> int:
        return self.stop(signal.SIGKILL, timeout=5.0)

    def result(self, sig: int = signal.SIGINT, timeout: float = 10.0, lines: int = 40) -> Result:
        """Stop the process (if it runs) and return its exit code and log tail."""
        return Result(self.stop(sig, timeout), self.tail(lines))


def run_node(exe: str, env: Mapping[str, str], params: Mapping[str, Any] | None = None, args: Iterable[str] = (),
             timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run a node or tool (``hybrid-testbed`` ...) to its end in its own session, stdout and stderr captured as
    text; killed (and ``subprocess.TimeoutExpired`` raised) after ``timeout`` s."""
    return subprocess.run([executable(exe), *args, *ros_args(params)], env=dict(env), capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=timeout, start_new_session=True)


class ProcessGroup:
    """Node processes of one test sharing an environment and a log directory; :meth:`stop_all` (or leaving the
    ``with`` block) stops every one, the last started first."""

    def __init__(self, env: Mapping[str, str], log_dir: Path) -> None:
        self.env, self.log_dir = dict(env), Path(log_dir)
        self.started: list[NodeProcess] = []

    def start(self, exe: str, params: Mapping[str, Any] | None = None, args: Iterable[str] = (),
              name: str | None = None, remap: Iterable[str] = ()) -> NodeProcess:
        proc = NodeProcess(exe, self.env, self.log_dir, params, args, name, remap)
        self.started.append(proc)
        return proc

    def __getitem__(self, name: str) -> NodeProcess:
        """The process last started under ``name``."""
        for proc in reversed(self.started):
            if proc.name == name:
                return proc
        raise KeyError(name)

    def alive(self) -> bool:
        return all(p.alive() for p in self.started)

    def output(self) -> str:
        return "\n".join(f"--- {p.name} ---\n{p.output()}" for p in self.started)

    def stop_all(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> dict[str, int]:
        """Stop every process (last started first); exit code by name."""
        return {p.name: p.stop(sig, timeout) for p in reversed(self.started)}

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


# -- the observer node ------------------------------------------------------------------------------------------
class TopicObserver:
    """A node in the test process (own rclpy context on ``domain``, a SingleThreadedExecutor, node namespace
    ``namespace``: relative names resolve in it).

    ``topics`` (name -> message class) are subscribed at once; every subscription keeps its messages in
    ``messages[name]`` and ``(time.monotonic(), msg)`` pairs in ``received[name]``.  Spin only from the thread that
    created it."""

    def __init__(self, domain: int, name: str = "test_observer", topics: Mapping[str, Any] | None = None,
                 namespace: str = "", qos: Any = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile

        use_localhost_discovery()
        self.domain = domain
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node(name, namespace=namespace, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.qos = qos if qos is not None else QoSProfile(depth=10)
        self.messages: dict[str, list[Any]] = {}
        self.received: dict[str, list[tuple[float, Any]]] = {}
        self.subscriptions: dict[str, Any] = {}
        self.publishers: dict[str, Any] = {}
        self._clients: dict[tuple[Any, str], Any] = {}
        for topic, msg_type in (topics or {}).items():
            self.subscribe(topic, msg_type)

    # topics
    def subscribe(self, topic: str, msg_type: Any, callback: Callable[[Any], None] | None = None,
                  qos: Any = None) -> list[Any]:
        """Subscribe ``topic``; record every message, then call ``callback(msg)``.  Returns ``messages[topic]``."""
        messages = self.messages.setdefault(topic, [])
        received = self.received.setdefault(topic, [])

        def on_message(msg: Any) -> None:
            messages.append(msg)
            received.append((time.monotonic(), msg))
            if callback is not None:
                callback(msg)

        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, on_message,
                                                                  qos if qos is not None else self.qos)
        return messages

    def publisher(self, topic: str, msg_type: Any, qos: Any = None) -> Any:
        """The observer's publisher on ``topic`` (created on first use)."""
        if topic not in self.publishers:
            self.publishers[topic] = self.node.create_publisher(msg_type, topic, qos if qos is not None else self.qos)
        return self.publishers[topic]

    def publish(self, topic: str, msg: Any) -> None:
        self.publisher(topic, type(msg)).publish(msg)

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, ()))

    def last(self, topic: str) -> Any:
        return self.messages[topic][-1] if self.messages.get(topic) else None

    # spinning and waiting
    def spin_once(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds: float) -> None:
        """Serve callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(0.01, left))

    def spin_until(self, cond: Callable[[], Any], timeout: float) -> bool:
        """Serve callbacks until ``cond()`` holds or ``timeout`` s passed; whether it holds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(cond())

    def wait_for(self, topic: str, count: int = 1, timeout: float = 10.0) -> bool:
        """Until ``count`` messages of ``topic`` arrived."""
        return self.spin_until(lambda: self.count(topic) >= count, timeout)

    def matched(self, subscribed: Iterable[str] | None = None, published: Iterable[str] | None = None) -> bool:
        """Whether each of the observer's subscriptions in ``subscribed`` (default all) sees a publisher and each of
        its publishers in ``published`` (default all) a subscriber."""
        subs = self.subscriptions if subscribed is None else {t: self.subscriptions[t] for t in subscribed}
        pubs = self.publishers if published is None else {t: self.publishers[t] for t in published}
        return (all(s.get_publisher_count() > 0 for s in subs.values())
                and all(p.get_subscription_count() > 0 for p in pubs.values()))

    def wait_matched(self, timeout: float = 15.0, subscribed: Iterable[str] | None = None,
                     published: Iterable[str] | None = None) -> bool:
        """Graph-based wait for :meth:`matched`."""
        subscribed = None if subscribed is None else list(subscribed)
        published = None if published is None else list(published)
        return self.spin_until(lambda: self.matched(subscribed, published), timeout)

    # services and parameters
    def call(self, future: Any, timeout: float = 10.0) -> Any:
        """Spin until ``future`` (a service call) is done; its result."""
        assert self.spin_until(future.done, timeout), "service call not answered"
        return future.result()

    def client(self, srv_type: Any, name: str) -> Any:
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def call_service(self, srv_type: Any, name: str, request: Any, timeout: float = 20.0) -> Any:
        """Wait for the service ``name`` (up to ``timeout`` s), call it, return the response."""
        cli = self.client(srv_type, name)
        assert self.spin_until(cli.service_is_ready, timeout), f"service {name} not available"
        return self.call(cli.call_async(request), timeout)

    def parameter_client(self, node: str) -> Any:
        from rclpy.parameter_client import AsyncParameterClient

        key = (AsyncParameterClient, node)
        if key not in self._clients:
            self._clients[key] = AsyncParameterClient(self.node, node)
        return self._clients[key]

    def _ready_parameter_client(self, node: str, timeout: float) -> Any:
        cli = self.parameter_client(node)
        assert self.spin_until(cli.services_are_ready, timeout), f"{node}: parameter services not available"
        return cli

    def get_parameters(self, node: str, names: Iterable[str], timeout: float = 20.0) -> dict[str, Any]:
        """Parameters of ``node`` by name, as Python values (``None``: not set)."""
        from rclpy.parameter import parameter_value_to_python

        names = list(names)
        cli = self._ready_parameter_client(node, timeout)
        # a read may be sent again: a service found ready can still miss its first reply when it has not yet
        # discovered this client's reply reader (the request arrives, the response goes nowhere)
        end = time.monotonic() + timeout
        while True:
            future = cli.get_parameters(names)
            if self.spin_until(future.done, min(5.0, max(0.0, end - time.monotonic()))):
                res = future.result()
                return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}
            assert time.monotonic() < end, f"{node}: get_parameters not answered in {timeout:g} s"

    def set_parameters(self, node: str, values: Mapping[str, Any] | Iterable[Any], timeout: float = 20.0
                       ) -> list[Any]:
        """Set parameters of ``node`` one by one (``name -> value``, or ``rclpy.parameter.Parameter`` objects);
        the ``SetParametersResult`` of each."""
        res = self.call(self._ready_parameter_client(node, timeout).set_parameters(_parameters(values)), timeout)
        return list(res.results)

    def set_parameters_atomically(self, node: str, values: Mapping[str, Any] | Iterable[Any],
                                  timeout: float = 20.0) -> Any:
        """Set parameters of ``node`` all or none; the one ``SetParametersResult``."""
        cli = self._ready_parameter_client(node, timeout)
        return self.call(cli.set_parameters_atomically(_parameters(values)), timeout).result

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)

    def __enter__(self) -> TopicObserver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _parameters(values: Mapping[str, Any] | Iterable[Any]) -> list[Any]:
    """``rclpy.parameter.Parameter`` objects from ``name -> value`` (type from the value) or as given."""
    from rclpy.parameter import Parameter

    if isinstance(values, Mapping):
        return [Parameter(k, value=v) for k, v in values.items()]
    return list(values)
