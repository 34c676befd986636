"""DDS on loopback and shared memory only (issue 18, item 5): a node started the suite's way (``ros_env``:
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the shipped Fast DDS profile) has no socket bound to a
non-loopback address -- read from ``/proc/<pid>/fd`` and ``/proc/net/{udp,udp6,tcp,tcp6}``, the discovery
multicast group joined on ``lo`` only (``/proc/net/igmp``) -- and still talks to the test's node both ways
(its topic arrives, its parameter service answers).  The same node opened with ``SUBNET`` (the opt-out) does bind
a non-loopback (wildcard) address: the check can fail."""

from __future__ import annotations

import ipaddress
import os
import re
from pathlib import Path

import pytest
from hybrid_common.dds_profile import PROFILE_ENV_VARS, profile_path
from ros_harness import NodeProcess, TopicObserver, ros_env, run_node
from sensor_msgs.msg import JointState

SIM = {"model": "lab-5story-si", "sample_rate": 50.0, "ground_motion": "sine", "duration": 120.0,
       "wait_for_subscribers": 0, "lockstep": False}
pytestmark = pytest.mark.skipif(not Path("/proc/net/udp").exists(), reason="needs Linux /proc/net")


def _hex_address(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """An address of ``/proc/net/udp*`` (``0100007F`` = 127.0.0.1: host byte order, little-endian words)."""
    raw = bytes.fromhex(text)
    return ipaddress.ip_address(b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4)))


def bound_addresses(pid: int) -> list[tuple[str, ipaddress.IPv4Address | ipaddress.IPv6Address, int]]:
    """``(table, local address, port)`` of every IP socket of process ``pid``."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            continue
        if m:
            inodes.add(m.group(1))
    out = []
    for table in ("udp", "udp6", "tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                addr, port = fields[1].rsplit(":", 1)
                out.append((table, _hex_address(addr), int(port, 16)))
    return out


def multicast_interfaces(group: ipaddress.IPv4Address) -> set[str]:
    """Interfaces on which this host joined the IPv4 multicast ``group`` (``/proc/net/igmp``)."""
    want = group.packed[::-1].hex().upper()
    found, device = set(), ""
    for line in Path("/proc/net/igmp").read_text().splitlines()[1:]:
        if not line.startswith((" ", "\t")):
            device = line.split()[1].rstrip(":")
        elif line.split()[0].upper() == want:
            found.add(device)
    return found


def _talks(obs: TopicObserver, proc: NodeProcess) -> None:
    obs.subscribe("/structure/sensors", JointState)
    assert obs.wait_for("/structure/sensors", 5, timeout=60.0), proc.tail()
    rate = obs.get_parameters("/structure_sim", ["sample_rate"], timeout=30.0)["sample_rate"]
    assert rate == SIM["sample_rate"]


@pytest.mark.timeout(180)
def test_node_binds_loopback_only_and_talks(tmp_path: Path, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert all(env[v] == str(profile_path()) for v in PROFILE_ENV_VARS) and profile_path().is_file()
    proc = NodeProcess("structure-sim", env, tmp_path / "logs", SIM)
    obs = TopicObserver(ros_domain, "loopback_probe")
    try:
        _talks(obs, proc)
        socks = bound_addresses(proc.pid)
        assert any(t.startswith("udp") for t, _, _ in socks), socks  # DDS over UDP is there ...
        for table, addr, port in socks:  # ... on loopback only (or a multicast group joined on lo only)
            if addr.is_multicast:
                assert multicast_interfaces(addr) <= {"lo"}, (addr, multicast_interfaces(addr))
            else:
                assert addr.is_loopback, f"{table} socket bound to {addr}:{port} (all: {socks})"
    finally:
        obs.close()
        assert proc.stop() == 0, proc.tail()


@pytest.mark.timeout(180)
def test_subnet_opt_out_binds_beyond_loopback(tmp_path: Path, ros_domain: int) -> None:
    env = ros_env(tmp_path, ros_domain)
    from hybrid_common.dds_profile import apply_profile

    assert not apply_profile(env, "SUBNET") and not any(v in env for v in PROFILE_ENV_VARS)
    proc = NodeProcess("structure-sim", env, tmp_path / "logs", SIM)
    obs = TopicObserver(ros_domain, "subnet_probe")
    try:
        _talks(obs, proc)
        socks = bound_addresses(proc.pid)
        assert any(not (a.is_loopback or a.is_multicast) for _, a, _ in socks), socks
    finally:
        obs.close()
        assert proc.stop() == 0, proc.tail()


@pytest.mark.parallel  # may run beside another test (pytest.ini): exit codes and a warning, no run
@pytest.mark.timeout(120)
def test_launcher_warns_on_subnet(tmp_path: Path, ros_domain: int) -> None:
    """``hybrid-testbed --discovery-range SUBNET`` warns before anything starts (here a bad ground motion ends the
    run at once, exit 2); ``LOCALHOST`` (the default) does not."""
    env = ros_env(tmp_path, ros_domain)
    args = ["--ground-motion", "no_such_record", "--quiet"]
    res = run_node("hybrid-testbed", env, args=[*args, "--discovery-range", "SUBNET"], timeout=100)
    assert res.returncode == 2, res.stderr
    assert "warning: --discovery-range SUBNET" in res.stderr and "every network interface" in res.stderr
    res = run_node("hybrid-testbed", env, args=args, timeout=100)
    assert res.returncode == 2 and "warning" not in res.stderr, res.stderr
