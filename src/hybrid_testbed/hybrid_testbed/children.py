"""Child processes of ``hybrid-testbed``: a node started through its console script (output to a log file, in its
own session, SIGTERM if the launcher dies), its stop (SIGINT, then SIGKILL) or its own end (:func:`wait_exit`), and
the plant's arguments."""

from __future__ import annotations

import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from hybrid_common.dds_profile import apply_profile
from hybrid_common.design_io import Design

from hybrid_common import contract

from .testbed_config import TestbedConfig


class ChildFailed(RuntimeError):
    """A node process exited unexpectedly (or the run could not be started / completed)."""


def find_exe(name: str) -> str | None:
    """A console script beside the interpreter (a venv need not be activated), else on ``PATH``."""
    here = Path(sys.executable).with_name(name)
    if here.is_file():
        return str(here)
    return shutil.which(name)


def _param_arg(key: str, value: Any) -> str:
    if isinstance(value, bool):
        v = "true" if value else "false"
    elif isinstance(value, float):
        v = repr(float(value))
    elif isinstance(value, int):
        v = str(value)
    else:
        v = str(value) or "''"  # an empty string in the override's YAML (a bare `key:=` does not parse)
    return f"{key}:={v}"


def ros_argv(exe: str, params: dict[str, Any], namespace: str = "") -> list[str]:
    """``exe --ros-args [-r __ns:=/NS -r /clock:=/NS/clock] -p k:=v ...``: in a namespace the simulation clock moves
    with the testbed (``/clock`` is global by convention; two lock-step testbeds in one domain must not share it)."""
    args = [exe, "--ros-args"]
    ns = namespace.strip("/")
    if ns:
        args += ["-r", f"__ns:=/{ns}", "-r", f"{contract.CLOCK}:={contract.resolve(ns, contract.CLOCK.lstrip('/'))}"]
    for k, v in params.items():
        args += ["-p", _param_arg(k, v)]
    return args


def live_argv(cfg: TestbedConfig) -> tuple[str, list[str], dict[str, Any]]:
    """``hybrid-live`` for ``--live`` / ``--live-page`` (docs/live.md): its executable, its arguments (the feed's and
    the page's address, the run's model, the testbed's namespace) and the two addresses
    (:func:`hybrid_testbed.live_feed.live_addresses`)."""
    from .live_feed import live_addresses

    exe, addr = find_exe("hybrid-live"), live_addresses(cfg.live, cfg.live_page)
    if not exe:
        raise ChildFailed("--live: console script hybrid-live not found (pip install -e src/hybrid_testbed)")
    argv = ["--live", f"{addr['host']}:{addr['port']}", "--live-page", str(addr["page_port"]), "--model", cfg.model,
            *ros_argv(exe, {}, cfg.namespace)[1:]]
    return exe, argv, addr


class Child:
    """A node process started through its console script, output to a log file, in its own session."""

    def __init__(self, name: str, exe: str, params: dict[str, Any], env: dict[str, str], log_dir: Path,
                 argv: list[str] | None = None, namespace: str = "") -> None:
        """``params``: ROS parameters (``--ros-args -p k:=v``); ``argv``: plain arguments instead (non-ROS tools);
        ``namespace``: the node's ROS namespace (``-r __ns:=/NS``; '' = the default namespace)."""
        self.name = name
        self.args = [exe, *argv] if argv is not None else ros_argv(exe, params, namespace)
        args = self.args
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("w")
        prefix: list[str] = []
        setpriv = shutil.which("setpriv")
        if setpriv:  # the child gets SIGTERM if the launcher dies without cleaning up (e.g. SIGKILL)
            prefix = [setpriv, "--pdeathsig", "SIGTERM", "--"]
        self.proc = subprocess.Popen(prefix + args, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.stopped_by_us = False

    @property
    def pid(self) -> int:
        """The process id."""
        return self.proc.pid

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""
        return self.proc.poll()

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait ``timeout`` s, then SIGKILL.  Returns the exit code."""
        if self.proc.poll() is None:
            self.stopped_by_us = True
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)
            except ProcessLookupError:
                pass
        self._log.close()
        return self.proc.returncode

    def tail(self, n: int = 20) -> str:
        """The last ``n`` lines of the child's log."""
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def wait_exit(child: Child, timeout_s: float, spin: Callable[[], object]) -> int | None:
    """Call ``spin()`` (e.g. one executor turn, 50 ms) until ``child`` exits by itself or ``timeout_s`` passed;
    its exit code, or None while it runs."""
    end = time.monotonic() + timeout_s
    while child.poll() is None and time.monotonic() < end:
        spin()
    return child.poll()


#: RTPS well-known ports (DDS): domain ``d`` uses ``7400 + 250 d`` plus a few dozen (two per participant, + 11).
DDS_PORT_BASE, DDS_DOMAIN_GAIN = 7400, 250
#: Offset within each domain's band from which no DDS participant binds (over 60 participants per domain needed).
DDS_FREE_OFFSET = 150


def ephemeral_port_floor() -> int:
    """The lowest port the kernel hands to sockets bound to port 0 (Linux ``ip_local_port_range``; 32768 else)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct loopback UDP ports that were free a moment ago, chosen at random where nothing else binds
    unasked: below the kernel's ephemeral range (sockets bound to port 0, Fast DDS's among them, never get one
    between this choice and the child's bind) and in the upper part of each DDS domain's port band (no
    participant of any domain takes one)."""
    floor = ephemeral_port_floor()
    candidates = [port for base in range(DDS_PORT_BASE, floor, DDS_DOMAIN_GAIN)
                  for port in range(base + DDS_FREE_OFFSET, base + DDS_DOMAIN_GAIN) if port < floor]
    random.shuffle(candidates)
    socks: list[socket.socket] = []
    try:
        for port in candidates:
            if len(socks) == n:
                break
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                s.close()
                continue
            socks.append(s)
        if len(socks) < n:
            raise ChildFailed(f"no {n} free UDP ports below {floor} outside the DDS port bands")
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def installed_p(cfg: TestbedConfig, design: Design) -> np.ndarray:
    """The passive devices in the (simulated) building: the design's ``p`` when ``passive: installed``, none (zeros)
    when ``emulated`` (the controller adds their forces)."""
    return np.asarray(design.p, dtype=float) if cfg.passive == "installed" else np.zeros(len(design.p))


def fake_daq_argv(cfg: TestbedConfig, design: Design, model_path: Path, daq_port: int, bridge_port: int) -> list[str]:
    """``fake-daq`` arguments for the run the sim would do: same model, design p, ground motion, rate, duration."""
    g = cfg.sim_ground_params()
    argv = ["--model", str(model_path), "--sample-rate", repr(float(cfg.sample_rate)),
            "--ground-motion", g["ground_motion"], "--component", g["component"],
            "--time-scale", repr(g["time_scale"]), "--duration", repr(g["duration"]), "--seed", str(g["seed"]),
            "--host", "127.0.0.1", "--port", str(daq_port), "--bridge-host", "127.0.0.1",
            "--bridge-port", str(bridge_port), "--exit-on-end", "--wait-for-bridge", "--wait-timeout", "0"]
    if "pga_g" in g:
        argv += ["--pga-g", repr(g["pga_g"])]
    elif "pga" in g:
        argv += ["--pga", repr(g["pga"])]
    if "ground_motion_file" in g:
        argv += ["--ground-motion-file", g["ground_motion_file"], "--file-units", g["file_units"]]
    if "excitation_band_low" in g:
        argv += ["--excitation-band", repr(g["excitation_band_low"]), repr(g["excitation_band_high"])]
    if "excitation_rms" in g:
        argv += ["--excitation-rms", repr(g["excitation_rms"])]
    for name, value in design.model.p_to_dict(installed_p(cfg, design)).items():
        argv += ["--p", f"{name}={float(value)!r}"]
    if cfg.evaluation_model:
        argv += ["--evaluation-model", cfg.evaluation_model]
    if cfg.daq_key_file:
        argv += ["--key-file", cfg.daq_key_file]
    if cfg.lockstep:
        # frame 0 waits for its answer as long as the sim's start would (wait_timeout 3600 s): the start handshake
        argv += ["--lockstep", "--lockstep-timeout", repr(float(cfg.lockstep_timeout)), "--start-timeout", "3600"]
    else:
        argv += ["--real-time-factor", repr(float(cfg.real_time_factor))]
    return argv


def child_env(discovery_range: str) -> dict[str, str]:
    """The caller's environment with ``ROS_AUTOMATIC_DISCOVERY_RANGE``, the suite's loopback-only Fast DDS profile
    for ``LOCALHOST`` / ``OFF`` (none for ``SUBNET``; :func:`hybrid_common.dds_profile.apply_profile`) and
    unbuffered Python output."""
    env = dict(os.environ)
    apply_profile(env, discovery_range)
    env["PYTHONUNBUFFERED"] = "1"
    return env

