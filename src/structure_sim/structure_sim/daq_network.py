"""The DAQ link's network (ROS-free): the loopback policy (the bridge and the fake DAQ bind to loopback unless
told otherwise) and the kernel's arrival stamps of the datagrams (:func:`receive`)."""

from __future__ import annotations

import ipaddress
import socket
import struct
import sys
import time
from typing import Any


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ::1 or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


#: Linux ``SO_TIMESTAMPNS`` (``<asm-generic/socket.h>``; Python's socket module does not name it): the kernel
#: stamps each datagram with the time it reached the socket (``CLOCK_REALTIME``, a ``struct timespec``).
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform == "linux" else None)
_TIMESPEC = struct.Struct("@ll")


def enable_receive_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp every datagram of ``sock`` on arrival; whether it will (:func:`receive`)."""
    if SO_TIMESTAMPNS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def receive(sock: socket.socket, stamped: bool) -> tuple[bytes, Any, float]:
    """One datagram of the non-blocking ``sock``: ``(data, source, t_arrival)``, ``t_arrival`` on the monotonic
    clock (s): the kernel's arrival stamp when ``stamped`` (moved from the wall clock to the monotonic one: the
    time the datagram waited for this thread counts as this PC's, not as the sender's), else the time it is read.
    Raises what ``recvfrom`` raises."""
    if not stamped:
        data, source = sock.recvfrom(65535)
        return data, source, time.monotonic()
    data, anc, _flags, source = sock.recvmsg(65535, socket.CMSG_SPACE(_TIMESPEC.size))
    now_mono, now_wall = time.monotonic(), time.time()
    for level, kind, cdata in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(cdata) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(cdata)
            return data, source, min(now_mono, now_mono - (now_wall - (sec + nsec * 1e-9)))
    return data, source, now_mono
