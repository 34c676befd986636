"""hybrid_testbed.children.free_udp_ports: UDP ports nothing else takes unasked (for the bridge and the fake DAQ)."""

from __future__ import annotations

import socket
from pathlib import Path

from hybrid_testbed.children import free_udp_ports


def test_ports_are_free_distinct_below_the_ephemeral_range_and_outside_every_dds_band():
    try:
        floor = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except OSError:
        floor = 32768
    ports = free_udp_ports(8)
    assert len(set(ports)) == 8
    for port in ports:
        assert port < floor, (port, floor)  # a socket bound to port 0 never gets it
        # RTPS (DDS) well-known ports of domain d: 7400 + 250 d + 0..(2 per participant + 11)
        assert port >= 7400 and (port - 7400) % 250 >= 150, port
    socks = []
    try:
        for port in ports:  # free: each one binds
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", port))
    finally:
        for s in socks:
            s.close()
