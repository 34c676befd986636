"""``hybrid-record``: rclpy node ``hybrid_record`` writing the contract topics to a crash-safe MCAP file.

Topics are the contract's relative names (:mod:`hybrid_common.contract`), subscribed in the node's namespace
(``--ros-args -r __ns:=/lab1`` records ``/lab1/structure/sensors``...); each MCAP channel is named by the
resolved (absolute) topic.  A ``topics`` entry with a leading ``/`` (``/structure/sensors``) is that absolute
topic.  By default every contract topic is recorded (:data:`hybrid_testbed.mcap_writer.DEFAULT_RECORD_TOPICS`: the
hot topics, the monitoring ones, ``controller/status`` and ``structure/realtime_status``, the latched ones).
Subscriptions are ``raw=True`` (the CDR bytes straight from the middleware are written, no decode/encode) with the
contract QoS (reliable, keep-last ``queue_depth``, volatile; transient local for the latched topics: the design
node's and the bridge's pre-test phase).  Each callback also takes what is already waiting in its subscription's
reader (up to :data:`DRAIN_MAX` messages), so one executor wait serves a burst: the SingleThreadedExecutor's cost per
wait, not the writing, limited a Python recorder (``benchmarks/bench_recording.py``: every message of 6 topics at
1 kHz kept now, 87 % lost before).  Log time = receive time (``time_source: receive``: the middleware's, on the
system clock; the node's clock when it runs on sim time) or the message's ``header.stamp`` (``time_source: header``,
e.g. for lock-step sim-time runs); publish time = ``header.stamp`` (receive time for types without a header).
The file is flushed every ``flush_every`` messages
or ``flush_interval`` seconds and is a valid MCAP after every flush (:mod:`hybrid_testbed.recording`), so a
crash loses at most that much; SIGINT/SIGTERM finish the file (summary + footer) and exit 0.  What was received
and lost, per topic, from the publication sequence numbers: :mod:`hybrid_testbed.record_accounting`.

Parameters: :data:`hybrid_testbed.parameters.RECORDER_PARAMETERS` (``hybrid-record --help`` lists them).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any

from hybrid_common.atomic_files import write_json_atomically
from hybrid_common.errors import ExitCode
from hybrid_common.params import declare_table, run_id_value

from hybrid_common import contract

from .mcap_writer import DEFAULT_RECORD_TOPICS, McapRecorder
from .message_definitions import RecordingError, has_header, header_stamp_ns
from .parameters import RECORDER_PARAMETERS
from .record_accounting import RecordCounts, lost_text
from .record_writer import RecordWriter

#: Recordable topics (every contract topic, relative name) -> ROS 2 type.
TOPIC_TYPES: dict[str, str] = dict(contract.TOPIC_TYPES)
#: What ``hybrid-record`` records by default: every contract topic (relative names; the launcher waits for the ones its
#: run publishes, ``hybrid_testbed.run_guards.record_wait_topics``).
DEFAULT_TOPICS: list[str] = list(DEFAULT_RECORD_TOPICS)
#: Messages one subscription callback takes beyond the one the executor handed it (what is already waiting), before
#: the executor serves the other topics.
DRAIN_MAX = 200
#: Latched contract topics (subscribed transient local, so the last value published before is recorded too; their
#: gaps are not losses: ``hybrid_testbed.record_accounting``).
LATCHED_TOPICS = frozenset({contract.DESIGN_ID, contract.PUSH_STATUS, contract.PRETEST_STATUS})


def contract_topic(topic: str) -> str:
    """The contract name of a ``topics`` entry (``structure/sensors`` or ``/structure/sensors``), or raise."""
    name = topic.strip().lstrip("/")
    if name not in TOPIC_TYPES:
        raise RecordingError(f"topics: {topic!r} is not a contract topic; allowed: {sorted(TOPIC_TYPES)} "
                             f"(relative: in the recorder's namespace; with a leading '/': absolute)")
    return name


def default_output() -> str:
    """The default output name: ``hybrid_record_<UTC time to the microsecond>Z_<pid>.mcap`` (two recorders started
    in the same second, or microsecond, get different names)."""
    now = time.time()
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(now)) + f".{int(now % 1 * 1e6):06d}"
    return f"hybrid_record_{stamp}Z_{os.getpid()}.mcap"


def make_node() -> Any:
    from hybrid_common.ros_runtime import refuse_undeclared_parameters
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile

    class RecorderNode(Node):
        def __init__(self) -> None:
            super().__init__(contract.NODE_RECORDER)
            refuse_undeclared_parameters(self)
            values = declare_table(self, RECORDER_PARAMETERS)
            output = str(values["output"]) or default_output()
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
            self.run_id = run_id_value(values)
            self.summary_file = str(values["summary_file"]) or f"{output}.summary.json"
            flush_interval = float(values["flush_interval"])
            self.counts = RecordCounts(resolved, frozenset(r for r, n in zip(resolved, names) if n in LATCHED_TOPICS))
            self.recorder = McapRecorder(output, flush_every=int(values["flush_every"]),
                                         flush_interval=flush_interval, fsync=bool(values["fsync"]),
                                         metadata={"node": self.get_fully_qualified_name(),
                                                   "topics": ",".join(resolved), "run_id": self.run_id})
            self.writer = RecordWriter(self.recorder, self.counts, flush_interval)
            depth = int(values["queue_depth"])
            self.subs = []
            for name, topic in zip(names, resolved):
                type_name = TOPIC_TYPES[name]
                qos = QoSProfile(depth=depth)
                if name in LATCHED_TOPICS or name in contract.HISTORY_TOPICS:  # the writer's history too
                    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
                self.recorder.channel(topic, type_name)
                taker: list[Any] = []  # the subscription, once made: its callback drains it
                sub = self.create_subscription(contract.message_class(type_name), topic,
                                               self._callback(topic, type_name, taker), qos, raw=True)
                taker.append(sub)
                self.subs.append(sub)
            self.writer.start()
            self.get_logger().info(f"recording {resolved} to {self.recorder.path}"
                                   + (f" (run {self.run_id})" if self.run_id else ""))

        def _callback(self, topic: str, type_name: str, taker: list[Any]) -> Any:
            """The subscription's callback: the message the executor took, then every one already waiting in the
            reader's history (at most :data:`DRAIN_MAX`), so one executor wait serves a burst (the executor's own
            cost per wait, not the recording, is what limits a Python recorder: ``benchmarks/bench_recording.py``)."""
            stamped = has_header(type_name)
            count = self.counts.topics[topic]
            header_time = self.time_source == "header"
            clock = self.get_clock()
            # the middleware's receive time (system clock, ns) unless the node runs on sim time (use_sim_time, set
            # at start): as exact as the clock's and without its cost (~10-30 us a call, a third of a message's)
            middleware_time = not getattr(clock, "ros_time_is_active", False)  # a ROSClock has it
            put = self.writer.put
            warned = [-math.inf]  # when the last gap warning went out (monotonic s): one a second at most

            def record(data: bytes, info: dict[str, Any]) -> None:
                missing = count.update(info.get("publication_sequence_number"))
                if missing and time.monotonic() - warned[0] >= 1.0:  # the logger's own throttle costs a frame lookup
                    warned[0] = time.monotonic()
                    self.get_logger().warning(f"{topic}: {missing} messages lost before sequence number "
                                              f"{count.last_sequence} ({count.gaps} so far)")
                stamp = header_stamp_ns(data) if stamped else None
                if header_time and stamp is not None:
                    log_time = stamp
                else:
                    log_time = (middleware_time and info.get("received_timestamp")) or clock.now().nanoseconds
                put((topic, type_name, data, log_time, log_time if stamp is None else stamp))

            def cb(data: bytes, info: dict[str, Any]) -> None:
                record(data, info)
                sub = taker[0]
                with sub.handle:
                    for _ in range(DRAIN_MAX):
                        taken = sub.handle.take_message(sub.msg_type, True)
                        if taken is None:
                            return
                        record(*taken)
            return cb

        def failed(self) -> bool:
            """The writer stopped on a write error (disk full): the node ends (exit 1)."""
            return bool(self.writer.error)

        def close(self) -> None:
            """Drain the queue, finish the file, write the summary file; sets :attr:`exit_code`."""
            for sub in self.subs:  # nothing more comes in while the queue drains
                self.destroy_subscription(sub)
            self.subs = []
            self.writer.stop()
            error = self.writer.error
            try:
                if not error:
                    self.recorder.add_metadata("hybrid_record.counts", _flat_counts(self.counts))
            finally:
                try:
                    self.recorder.close()
                except RecordingError as exc:  # the last chunk did not fit: the flushed data stays readable
                    error = str(exc)
                    held = self.recorder.flushed_count
                    self.counts.not_written += max(0, self.counts.written - held)
                    self.counts.written = held
            summary = self.counts.summary(self.get_fully_qualified_name(), str(self.recorder.path), self.run_id,
                                          error)
            try:
                write_json_atomically(self.summary_file, summary, sort_keys=True)
            except OSError as exc:
                print(f"hybrid_record: cannot write summary_file {self.summary_file}: {exc}", file=sys.stderr)
            if error:
                print(f"hybrid_record: {error}", file=sys.stderr)
                self.exit_code = int(ExitCode.RUNTIME)
            elif self.counts.lost:
                print(f"hybrid_record: incomplete recording {self.recorder.path}: {lost_text(self.counts)} "
                      f"(summary: {self.summary_file})", file=sys.stderr)
                self.exit_code = int(ExitCode.SOLVER_OR_INCOMPLETE)
            else:
                print(f"hybrid_record: {self.counts.written} messages written to {self.recorder.path}, none lost "
                      f"(summary: {self.summary_file})", file=sys.stderr)

        exit_code = int(ExitCode.OK)

    return RecorderNode()


def _flat_counts(counts: RecordCounts) -> dict[str, str]:
    """MCAP metadata (string -> string) of the counts: ``lost``, ``written`` and ``<topic>.<key>``."""
    out = {"lost": str(counts.lost), "written": str(counts.written)}
    for topic, c in counts.topics.items():
        out.update({f"{topic}.{k}": str(v) for k, v in c.as_dict().items()})
    return out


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
    """Entry point of ``hybrid-record``: 0 on SIGINT/SIGTERM (and ``--help``) with nothing lost; 4 when messages
    were lost (the count on stderr and in the summary file); 1 on a write error (disk full); 2 on bad parameters
    or an output file another recorder holds."""
    from hybrid_common.ros_runtime import parse_node_command_line, run_node

    argv = list(sys.argv if args is None else args)
    parse_node_command_line(build_parser(), argv)  # --help exits 0 here; anything else before --ros-args: exit 2
    made: list[Any] = []

    def make() -> Any:
        made.append(make_node())
        return made[0]

    code = run_node(make, contract.NODE_RECORDER, argv, startup_errors=(RecordingError, ValueError),
                    done=lambda node: node.failed(), on_close=lambda node: node.close())
    return code if code != ExitCode.OK or not made else made[0].exit_code


if __name__ == "__main__":
    sys.exit(main())
