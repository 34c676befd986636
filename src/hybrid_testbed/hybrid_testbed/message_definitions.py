"""ROS 2 message definitions for MCAP (ROS-free): the ``ros2msg`` schema text of a type (its ``.msg`` followed by
each dependency after a ``====`` line and ``MSG: pkg/Type``), built from the installed ``share/<pkg>/msg/*.msg``
files (venv, ``AMENT_PREFIX_PATH``, ``/opt/ros/*``) with built-in copies of the few types the contract uses as
fallback; which types carry a ``std_msgs/Header`` and its stamp in CDR bytes; :class:`RecordingError`, the error of
every recording module."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

#: ROS types whose first field is a ``std_msgs/Header`` (their ``header.stamp`` is the publish time).
STAMPED_TYPES = frozenset({"sensor_msgs/JointState", "geometry_msgs/AccelStamped", "diagnostic_msgs/DiagnosticArray"})

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
               "int64", "uint64", "string", "wstring"}

_BUILTIN_MSGS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/JointState": "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                              "float64[] effort\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Accel": "Vector3  linear\nVector3  angular\n",
    "geometry_msgs/AccelStamped": "std_msgs/Header header\nAccel accel\n",
}


class RecordingError(ValueError):
    """Invalid recording input (unknown type, bad path, ...); the message names the field."""


def short_type_name(type_name: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs/JointState``."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    if len(parts) == 2:
        return type_name.strip()
    raise RecordingError(f"type: expected 'pkg/msg/Type' or 'pkg/Type', got {type_name!r}")


def has_header(type_name: str) -> bool:
    """Whether messages of ``type_name`` start with a ``std_msgs/Header`` (:data:`STAMPED_TYPES`)."""
    return short_type_name(type_name) in STAMPED_TYPES


def _share_dirs() -> list[Path]:
    dirs = [Path(sys.prefix) / "share"]
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            dirs.append(Path(p) / "share")
    dirs += sorted(Path("/opt/ros").glob("*/share")) if Path("/opt/ros").is_dir() else []
    return dirs


def _msg_text(short: str) -> str:
    pkg, name = short.split("/")
    for d in _share_dirs():
        f = d / pkg / "msg" / f"{name}.msg"
        if f.is_file():
            return f.read_text()
    if short in _BUILTIN_MSGS:
        return _BUILTIN_MSGS[short]
    searched = [str(d) for d in _share_dirs()]
    raise RecordingError(f"type: no message definition found for {short!r} (searched {searched})")


def _field_types(text: str, pkg: str) -> list[str]:
    out = []
    for line in text.splitlines():
        s = line.split("#", 1)[0].strip()
        if not s:
            continue  # comments (constants have primitive types and are skipped below)
        t = re.sub(r"\[.*?\]$", "", s.split()[0])
        t = re.sub(r"<=\d+$", "", t)
        if t in _PRIMITIVES or t.startswith(("string<", "wstring<")):
            continue
        if t == "Header":
            out.append("std_msgs/Header")
        elif "/" in t:
            out.append(short_type_name(t))
        else:
            out.append(f"{pkg}/{t}")
    return out


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name`` with all its dependencies (depth-first, each once)."""
    root = short_type_name(type_name)
    text = _msg_text(root)
    seen = {root}
    parts = [text.rstrip("\n")]
    stack = list(reversed(_field_types(text, root.split("/")[0])))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dtext = _msg_text(dep)
        parts.append("=" * 80 + f"\nMSG: {dep}\n" + dtext.rstrip("\n"))
        stack.extend(reversed(_field_types(dtext, dep.split("/")[0])))
    return "\n".join(parts) + "\n"


def header_stamp_ns(cdr: bytes) -> int | None:
    """``header.stamp`` (ns) of a CDR message whose first field is a ``std_msgs/Header`` (little-endian CDR)."""
    if len(cdr) < 12:
        return None
    little = cdr[1] in (0x01, 0x03)
    sec = int.from_bytes(cdr[4:8], "little" if little else "big", signed=True)
    nsec = int.from_bytes(cdr[8:12], "little" if little else "big")
    return sec * 1_000_000_000 + nsec
