"""``hybrid-record``: rclpy node ``hybrid_record`` writing the contract topics to a crash-safe MCAP file.

Subscriptions are ``raw=True`` (the CDR bytes straight from the middleware are written, no decode/encode) with
the contract QoS (reliable, keep-last 10, volatile).  Log time = receive time (``time_source: receive``, the
node's clock) or the message's ``header.stamp`` (``time_source: header``, e.g. for lock-step sim-time runs);
publish time = ``header.stamp``.  The file is flushed (chunk finished, file flushed) every ``flush_every``
messages or ``flush_interval`` seconds, so a crash loses at most that much; SIGINT/SIGTERM finish the file
(summary + footer) and exit 0.

Parameters: ``output`` (path; default ``hybrid_record_<UTC time>.mcap`` in the working directory),
``topics`` (string array; default the five contract topics below plus ``/actuators/tendon_tension``; each must
be a contract topic), ``flush_every`` (int >= 1, default 200), ``flush_interval`` (s > 0, default 0.25),
``time_source`` (``receive`` | ``header``), ``fsync`` (bool), ``queue_depth`` (int >= 1, default 10: the contract's
keep-last depth; a deeper reader history lets the middleware buffer while Python falls behind a fast run, e.g.
``hybrid-testbed --record`` uses 2000; reliability and durability stay the contract's).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from .recording import CONTRACT_TOPICS, McapRecorder, RecordingError, header_stamp_ns

TOPIC_TYPES = dict(CONTRACT_TOPICS, **{"/actuators/tendon_tension": "sensor_msgs/msg/JointState"})
DEFAULT_TOPICS = list(TOPIC_TYPES)


def _msg_class(type_name: str) -> Any:
    pkg, _, name = type_name.split("/")
    mod = __import__(f"{pkg}.msg", fromlist=[name])
    return getattr(mod, name)


def make_node() -> Any:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    class RecorderNode(Node):
        def __init__(self) -> None:
            super().__init__("hybrid_record")
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            output = self.declare_parameter("output", f"hybrid_record_{stamp}.mcap").value
            topics = list(self.declare_parameter("topics", DEFAULT_TOPICS).value)
            flush_every = int(self.declare_parameter("flush_every", 200).value)
            flush_interval = float(self.declare_parameter("flush_interval", 0.25).value)
            self.time_source = str(self.declare_parameter("time_source", "receive").value)
            fsync = bool(self.declare_parameter("fsync", False).value)
            depth = self.declare_parameter("queue_depth", 10).value
            if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
                raise RecordingError(f"queue_depth: must be an integer >= 1, got {depth!r}")
            if self.time_source not in ("receive", "header"):
                raise RecordingError(f"time_source: must be 'receive' or 'header', got {self.time_source!r}")
            if not output:
                raise RecordingError("output: must be a file path")
            unknown = [t for t in topics if t not in TOPIC_TYPES]
            if unknown or not topics:
                raise RecordingError(f"topics: {unknown or topics} not recordable; allowed: {DEFAULT_TOPICS}")
            self.recorder = McapRecorder(output, flush_every=flush_every, flush_interval=flush_interval,
                                         fsync=fsync, metadata={"node": "hybrid_record", "topics": ",".join(topics)})
            qos = QoSProfile(depth=depth)
            self.subs = []
            for topic in topics:
                type_name = TOPIC_TYPES[topic]
                self.recorder.channel(topic, type_name)
                cb = self._callback(topic, type_name)
                self.subs.append(self.create_subscription(_msg_class(type_name), topic, cb, qos, raw=True))
            self.timer = self.create_timer(min(flush_interval, 0.5), self.recorder.maybe_flush)
            self.get_logger().info(f"recording {topics} to {self.recorder.path}")

        def _callback(self, topic: str, type_name: str) -> Any:
            def cb(data: bytes) -> None:
                stamp = header_stamp_ns(data)
                if self.time_source == "header" and stamp is not None:
                    log_time = stamp
                else:
                    log_time = self.get_clock().now().nanoseconds
                self.recorder.write_raw(topic, type_name, data, log_time, stamp)
            return cb

        def close(self) -> None:
            self.recorder.close()

    return RecorderNode()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``hybrid-record``; exit code 0 on SIGINT/SIGTERM, 2 on bad parameters."""
    from hybrid_common.ros_runtime import run_node

    return run_node(make_node, "hybrid_record", args, startup_errors=(RecordingError, ValueError),
                    on_close=lambda node: node.close())

if __name__ == "__main__":
    sys.exit(main())
