"""MCAP -> CSV (ROS-free): :func:`mcap_to_csv` writes one CSV per topic (``log_time_s``, ``stamp_s`` and the
message fields; JointState columns named ``<name>.position|velocity|effort``)."""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .mcap_reader import RecordedMessage, read_messages


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    slots = getattr(obj, "__slots__", None) or [k for k in vars(obj) if not k.startswith("_")]
    for k in slots:
        v = getattr(obj, k)
        key = f"{prefix}{k}"
        if isinstance(v, (int, float, str, bool)):
            out[key] = v
        elif isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
            vals = list(v)
            for i, x in enumerate(vals):
                out[f"{key}[{i}]"] = x
        elif v is not None:
            out.update(_flatten(v, key + "."))
    return out


def message_row(m: RecordedMessage) -> dict[str, Any]:
    """One CSV row of a decoded message: times (s) and fields (JointState by joint name)."""
    d = m.decoded
    row: dict[str, Any] = {"log_time_s": m.log_time_ns * 1e-9}
    header = getattr(d, "header", None)
    if header is not None:
        row["stamp_s"] = header.stamp.sec + header.stamp.nanosec * 1e-9
        row["frame_id"] = header.frame_id
    if m.type_name == "sensor_msgs/JointState":
        for field in ("position", "velocity", "effort"):
            vals = list(getattr(d, field))
            for name, v in zip(d.name, vals):
                row[f"{name}.{field}"] = v
    elif d is not None:
        flat = _flatten(d)
        row.update({k: v for k, v in flat.items() if not k.startswith("header.")})
    return row


def mcap_to_csv(path: str | Path, out_dir: str | Path, topics: Iterable[str] | None = None) -> dict[str, Path]:
    """One CSV per topic (``/structure/sensors`` -> ``structure_sensors.csv``); returns ``{topic: csv path}``."""
    res = read_messages(path, topics)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    by_topic: dict[str, list[dict[str, Any]]] = {}
    for m in res.messages:
        by_topic.setdefault(m.topic, []).append(message_row(m))
    files = {}
    for topic, rows in by_topic.items():
        keys: list[str] = []
        for r in rows:
            keys += [k for k in r if k not in keys]
        f = out / (topic.strip("/").replace("/", "_") + ".csv")
        with f.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        files[topic] = f
    return files
