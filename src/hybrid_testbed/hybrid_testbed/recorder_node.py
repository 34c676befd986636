"""``hybrid-record``: rclpy node ``hybrid_record`` writing the contract topics to a crash-safe MCAP file.

Topics are the contract's relative names (:mod:`hybrid_common.contract`), subscribed in the node's namespace
(``--ros-args -r __ns:=/lab1`` records ``/lab1/structure/sensors``...); each MCAP channel is named by the
resolved (absolute) topic.  A ``topics`` entry with a leading ``/`` (``/structure/sensors``) is that absolute
topic.  Subscriptions are ``raw=True`` (the CDR bytes straight from the middleware are written, no
decode/encode) with the contract QoS (reliable, keep-last ``queue_depth``, volatile; transient local for the
latched design-node topics).  Log time = receive time (``time_source: receive``, the node's clock) or the
message's ``header.stamp`` (``time_source: header``, e.g. for lock-step sim-time runs); publish time =
``header.stamp`` (receive time for types without a header).  The file is flushed every ``flush_every`` messages
or ``flush_interval`` seconds and is a valid MCAP after every flush (:mod:`hybrid_testbed.recording`), so a
crash loses at most that much; SIGINT/SIGTERM finish the file (summary + footer) and exit 0.

Parameters: :data:`hybrid_testbed.parameters.RECORDER_PARAMETERS` (``hybrid-record --help`` lists them).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from hybrid_common.params import declare_table

from hybrid_common import contract

from .mcap_writer import DEFAULT_RECORD_TOPICS, McapRecorder
from .message_definitions import RecordingError, has_header, header_stamp_ns
from .parameters import RECORDER_PARAMETERS

#: Recordable topics (every contract topic, relative name) -> ROS 2 type.
TOPIC_TYPES: dict[str, str] = dict(contract.TOPIC_TYPES)
#: What ``hybrid-record`` records by default (relative names; the launcher waits for these subscriptions).
DEFAULT_TOPICS: list[str] = list(DEFAULT_RECORD_TOPICS)
#: Latched contract topics (subscribed transient local, so the last value published before is recorded too).
LATCHED_TOPICS = frozenset({contract.DESIGN_ID, contract.PUSH_STATUS})


def contract_topic(topic: str) -> str:
    """The contract name of a ``topics`` entry (``structure/sensors`` or ``/structure/sensors``), or raise."""
    name = topic.strip().lstrip("/")
    if name not in TOPIC_TYPES:
        raise RecordingError(f"topics: {topic!r} is not a contract topic; allowed: {sorted(TOPIC_TYPES)} "
                             f"(relative: in the recorder's namespace; with a leading '/': absolute)")
    return name


def make_node() -> Any:
    from hybrid_common.ros_runtime import refuse_undeclared_parameters
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile

    class RecorderNode(Node):
        def __init__(self) -> None:
            super().__init__(contract.NODE_RECORDER)
            refuse_undeclared_parameters(self)
            values = declare_table(self, RECORDER_PARAMETERS)
            output = str(values["output"]) or f"hybrid_record_{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap"
            topics = [str(t) for t in values["topics"]]
            if not topics:
                raise RecordingError(f"topics: empty; give contract topics, e.g. {DEFAULT_TOPICS}")
            names = [contract_topic(t) for t in topics]
            # the recorded topic: relative -> in this namespace (remaps apply); '/name' -> absolute, as given
            resolved = [self.resolve_topic_name(t.strip() if t.strip().startswith("/") else n)
                        for t, n in zip(topics, names)]
            dup = sorted({r for r in resolved if resolved.count(r) > 1})
            if dup:
                raise RecordingError(f"topics: {dup} given twice")
            self.time_source = str(values["time_source"])
            flush_interval = float(values["flush_interval"])
            self.recorder = McapRecorder(output, flush_every=int(values["flush_every"]),
                                         flush_interval=flush_interval, fsync=bool(values["fsync"]),
                                         metadata={"node": self.get_fully_qualified_name(),
                                                   "topics": ",".join(resolved)})
            depth = int(values["queue_depth"])
            self.subs = []
            for name, topic in zip(names, resolved):
                type_name = TOPIC_TYPES[name]
                qos = QoSProfile(depth=depth)
                if name in LATCHED_TOPICS:
                    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
                self.recorder.channel(topic, type_name)
                cb = self._callback(topic, type_name)
                self.subs.append(self.create_subscription(contract.message_class(type_name), topic, cb, qos,
                                                          raw=True))
            self.timer = self.create_timer(min(flush_interval, 0.5), self.recorder.maybe_flush)
            self.get_logger().info(f"recording {resolved} to {self.recorder.path}")

        def _callback(self, topic: str, type_name: str) -> Any:
            stamped = has_header(type_name)

            def cb(data: bytes) -> None:
                stamp = header_stamp_ns(data) if stamped else None
                if self.time_source == "header" and stamp is not None:
                    log_time = stamp
                else:
                    log_time = self.get_clock().now().nanoseconds
                self.recorder.write_raw(topic, type_name, data, log_time, stamp if stamped else log_time)
            return cb

        def close(self) -> None:
            self.recorder.close()

    return RecorderNode()


def build_parser() -> argparse.ArgumentParser:
    """The command line in front of the ROS arguments (only ``--help``: everything else is a ROS parameter)."""
    from hybrid_common.ros_runtime import node_argument_parser

    return node_argument_parser(
        "hybrid-record", "", RECORDER_PARAMETERS,
        description="Record the contract topics (hybrid_common.contract) of the node's namespace to a crash-safe "
                    "MCAP file (readable by the standard mcap readers even after SIGKILL). SIGINT/SIGTERM finish "
                    "the file and exit 0.",
        epilog=f"recordable topics: {', '.join(sorted(TOPIC_TYPES))}\nexample: hybrid-record --ros-args "
               f"-p output:=run.mcap -r __ns:=/lab1")


def main(args: list[str] | None = None) -> int:
    """Entry point of ``hybrid-record``; exit code 0 on SIGINT/SIGTERM (and ``--help``), 2 on bad parameters."""
    from hybrid_common.ros_runtime import parse_node_command_line, run_node

    argv = list(sys.argv if args is None else args)
    parse_node_command_line(build_parser(), argv)  # --help exits 0 here; anything else before --ros-args: exit 2
    return run_node(make_node, contract.NODE_RECORDER, argv, startup_errors=(RecordingError, ValueError),
                    on_close=lambda node: node.close())


if __name__ == "__main__":
    sys.exit(main())
