"""Crash-safe MCAP writer of the contract topics (ROS-free: ``mcap`` + ``mcap_ros2``).

* :class:`McapRecorder` writes ROS 2 CDR messages (profile ``ros2``, schema encoding ``ros2msg``, message
  encoding ``cdr``) readable by Foxglove and PlotJuggler.  Messages are either raw CDR bytes (what an rclpy
  ``raw=True`` subscription delivers) or plain objects/dicts encoded with ``mcap_ros2``'s CDR encoder.
* Crash safety: the writer finishes the current chunk and writes it to the file every ``flush_every`` messages
  or ``flush_interval`` seconds (whichever first; :meth:`McapRecorder.flush` on demand), with ``fsync`` if
  asked.  After every flush the file ends with a *summary-less tail* (``DataEnd``, a ``Footer`` with
  ``summary_start = 0``, the magic): a valid MCAP without summary section, which the standard readers
  (``mcap.reader.make_reader(...).iter_messages()``, ``mcap_ros2.reader.read_ros2_messages``) read linearly.
  The next flush replaces that tail in an order that keeps the file valid at every instant (see
  :meth:`McapRecorder._commit`), so a process killed with SIGKILL, even in the middle of a flush, leaves a file
  the standard readers open, holding every message flushed before.  :func:`read_messages` reads such a file
  too and reports ``complete = False`` (no summary: the recording was not finished); :meth:`McapRecorder.close`
  writes the summary (index, statistics) and the real footer.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import time
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from hybrid_common import contract

from .message_definitions import RecordingError, header_stamp_ns, message_definition, short_type_name

#: The contract topics recorded by default (relative names: ``hybrid-record`` records them in its namespace): every
#: topic of the contract (``contract.TOPICS``), the hot ones and the monitoring ones, the status topics
#: (``controller/status``: the controller's mode and counters; ``structure/realtime_status``: the plant's real-time
#: figures) and the latched ones among them, so that a recording is the run as it was watched
#: (``hybrid-live --replay``, docs/live.md).  A topic nobody publishes in a run (``controller/passive_forces``
#: without passive emulation, ``testbed_bridge/pretest`` outside DAQ mode) is simply empty.
DEFAULT_RECORD_TOPICS: tuple[str, ...] = tuple(t.name for t in contract.TOPICS)


class _Spool:
    """Output stream of the ``mcap`` writer: collects the bytes it writes (taken at each flush) and counts the
    file offset, so that the writer's own offsets (chunk and summary indexes) are those of the file."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.offset = 0  # file offset of buf[0] = bytes already taken

    def write(self, data: bytes) -> int:
        self.buf += data
        return len(data)

    def tell(self) -> int:
        return self.offset + len(self.buf)

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        data = bytes(self.buf)
        self.offset += len(data)
        self.buf.clear()
        return data


class RecordingWriteError(RecordingError):
    """Writing the output failed (disk full, file size limit, I/O error): the recording ends; the file stays
    readable up to the last flush.  ``hybrid-record`` exits 1 (``ExitCode.RUNTIME``)."""


def take_exclusively(path: Path) -> int:
    """Open ``path`` for writing, created if need be, holding an exclusive ``flock`` for the life of the file
    descriptor, then truncate it; a file another process holds (another recorder writing it) is refused with
    :class:`RecordingError` (``hybrid-record``: exit 2) and left untouched."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise RecordingError(f"output: cannot open {path}: {exc.strerror}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        raise RecordingError(f"output: {path} is being written by another process (it holds the file's lock); "
                             f"give another output file") from exc
    os.ftruncate(fd, 0)
    return fd


def _summaryless_tail() -> tuple[bytes, bytes]:
    """``(DataEnd + Footer(summary_start=0) + magic, Footer(0) + magic)``: the end of an unfinished file."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer
    from mcap.writer import MCAP0_MAGIC

    rb = RecordBuilder()
    DataEnd(data_section_crc=0).write(rb)
    data_end = rb.end()
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(rb)
    footer = rb.end() + MCAP0_MAGIC
    return data_end + footer, footer


def _pwrite(fd: int, data: bytes, offset: int) -> None:
    """Write all of ``data`` at ``offset`` (``os.pwrite`` may write less than asked)."""
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


class McapRecorder:
    """Crash-safe MCAP writer of ROS 2 messages.

    ``path``: output file (parent directories created); ``flush_every``: finish the chunk and flush after this
    many messages (>= 1); ``flush_interval``: ... or after this many seconds (> 0); ``fsync``: also fsync the file
    at each flush; ``compression``: ``zstd``, ``lz4`` or ``none`` (per chunk).
    """

    def __init__(self, path: str | Path, flush_every: int = 200, flush_interval: float = 0.25, fsync: bool = False,
                 compression: str = "zstd", chunk_size: int = 256 * 1024, metadata: dict[str, str] | None = None
                 ) -> None:
        from mcap.writer import CompressionType, Writer

        if isinstance(flush_every, bool) or int(flush_every) < 1:
            raise RecordingError(f"flush_every: must be an integer >= 1, got {flush_every!r}")
        if not (np.isfinite(flush_interval) and flush_interval > 0):
            raise RecordingError(f"flush_interval: must be a finite number > 0 s, got {flush_interval!r}")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise RecordingError(f"compression: must be one of {list(comp)}, got {compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = take_exclusively(self.path)
        self._spool = _Spool()
        self._tail, self._footer0 = _summaryless_tail()
        self._tail_at = -1  # file offset of the summary-less tail (-1: nothing written yet)
        # Writer takes any object with write/tell/flush (all it calls); its annotation names the IO class
        self._w = Writer(cast(IO[bytes], self._spool), chunk_size=chunk_size, compression=comp[compression])
        from mcap_ros2 import __version__ as ros2_version

        self._w.start(profile="ros2", library=f"hybrid_testbed.recording (mcap-ros2-support {ros2_version})")
        if metadata:
            self._w.add_metadata("hybrid_design", {str(k): str(v) for k, v in metadata.items()})
        self.flush_every = int(flush_every)
        self.flush_interval = float(flush_interval)
        self.fsync = bool(fsync)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._encoders: dict[str, Any] = {}
        self._pending = 0
        self._last_flush = time.monotonic()
        self.count = 0
        self.flushed_count = 0
        self.closed = False
        self.failed = ""  # the write error that ended the recording ('' = none)
        self._commit(self._spool.take() + self._tail)  # header (+ metadata): a valid empty file from the start

    # -- registration ----------------------------------------------------------------------------
    def _schema_id(self, type_name: str) -> int:
        short = short_type_name(type_name)
        if short not in self._schemas:
            self._schemas[short] = self._w.register_schema(short, "ros2msg", message_definition(short).encode())
        return self._schemas[short]

    def channel(self, topic: str, type_name: str) -> int:
        """Register (once) the channel of ``topic`` with type ``type_name``; returns its id."""
        if not topic.startswith("/"):
            raise RecordingError(f"topic: must be an absolute name starting with '/', got {topic!r}")
        short = short_type_name(type_name)
        if topic in self._channels:
            cid, t = self._channels[topic]
            if t != short:
                raise RecordingError(f"topic {topic}: already recorded as {t}, not {short}")
            return cid
        cid = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=self._schema_id(short))
        self._channels[topic] = (cid, short)
        return cid

    # -- writing ---------------------------------------------------------------------------------
    def write_raw(self, topic: str, type_name: str, data: bytes, log_time_ns: int | None = None,
                  publish_time_ns: int | None = None) -> None:
        """Write CDR-serialised bytes (e.g. from an rclpy ``raw=True`` subscription)."""
        if self.closed or self.failed:
            raise RecordingError(f"recorder: {self.failed or 'already closed'}")
        cid = self.channel(topic, type_name)
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        pub = header_stamp_ns(data) if publish_time_ns is None else int(publish_time_ns)
        self._w.add_message(channel_id=cid, log_time=log_time, publish_time=log_time if pub is None else pub,
                            sequence=self.count, data=bytes(data))
        self.count += 1
        self._pending += 1
        if self._pending >= self.flush_every or time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def encode(self, type_name: str, message: Any) -> bytes:
        """CDR bytes of ``message`` (an object with the fields as attributes, or a dict) for ``type_name``."""
        from mcap_ros2.writer import serialize_dynamic

        short = short_type_name(type_name)
        if short not in self._encoders:
            self._encoders[short] = serialize_dynamic(short, message_definition(short))[short]
        return self._encoders[short](message)

    def write(self, topic: str, type_name: str, message: Any, log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        """Encode ``message`` (dict or object) with ``mcap_ros2``'s CDR encoder and write it."""
        self.write_raw(topic, type_name, self.encode(type_name, message), log_time_ns, publish_time_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record ``name`` (string -> string), written with the next flush (e.g. counts at close)."""
        if self.closed or self.failed:
            raise RecordingError(f"recorder: {self.failed or 'already closed'}")
        self._w.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Finish the current chunk and write it to the file, followed by the summary-less tail (and fsync if
        configured): from then on the standard readers see every message written so far."""
        if self.closed or self.failed:
            return
        self._w.flush()
        data = self._spool.take()
        if data:
            self._commit(data + self._tail)
        self._pending = 0
        self._last_flush = time.monotonic()
        self.flushed_count = self.count

    def _commit(self, new: bytes) -> None:
        """Replace the file's summary-less tail by ``new`` (records ending with a footer and the magic), so that
        the file is a valid MCAP at every instant, whenever the process is killed.

        The file is ``[data][tail]``.  (a) A summary-less footer goes at the new end of the file (a small write,
        beyond the old end: the file is ``[data][tail][hole][footer]``; a reader finds that footer at the end,
        reads linearly and stops at the old tail's footer); (b) the middle of ``new`` fills the hole (the old
        tail still ends the linear read); (c) the first ``len(tail)`` bytes of ``new`` replace the old tail in
        one small write; (d) ``new``'s own footer, when it is not the summary-less one (``close``).  Only (a),
        (c), (d) change what a reader sees; each is one write of at most 50 bytes, which a SIGKILL does not
        split (unless it straddles a page boundary and the signal lands inside that system call).

        A write that fails (disk full: ``ENOSPC``; the file size limit: ``EFBIG``; any ``OSError``) ends the
        recording: the file is cut back to its old end (the old tail, still intact: (c) is an overwrite of
        bytes already on disk), so it stays the valid MCAP of the last successful flush, and
        :class:`RecordingWriteError` names the file, the error and the messages it holds.
        """
        footer = self._footer0
        x = self._tail_at
        valid_end = x + len(self._tail) if x >= 0 else 0  # where the valid file ends if a write fails now
        try:
            if x < 0 or len(new) < len(self._tail) + len(footer):  # the first write (or a tiny one): one write
                _pwrite(self._fd, new, max(x, 0))
            else:
                end = x + len(new) - len(footer)
                _pwrite(self._fd, footer, end)  # (a)
                _pwrite(self._fd, new[len(self._tail):len(new) - len(footer)], x + len(self._tail))  # (b)
                _pwrite(self._fd, new[:len(self._tail)], x)  # (c)
                valid_end = end + len(footer)  # the new data, ending with the summary-less footer
                if new[-len(footer):] != footer:
                    _pwrite(self._fd, new[-len(footer):], end)  # (d)
            if self.fsync:
                os.fsync(self._fd)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, valid_end)
            what = {errno.ENOSPC: "disk full", errno.EFBIG: "file size limit reached",
                    errno.EDQUOT: "disk quota exceeded"}.get(exc.errno or 0, "write failed")
            self.failed = (f"output: cannot write {self.path}: {what} ({exc.strerror}); the recording ends there: "
                           f"the file holds the {self.flushed_count} messages flushed before (a valid MCAP "
                           f"without summary)")
            raise RecordingWriteError(self.failed) from exc
        self._tail_at = self._spool.offset

    def maybe_flush(self) -> None:
        """Flush if ``flush_interval`` has passed since the last flush (call from a timer)."""
        if self._pending and time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def close(self) -> None:
        """Write the summary (index, statistics) and footer, and close the file."""
        if self.closed:
            return
        try:
            if not self.failed:
                self._w.finish()
                self._commit(self._spool.take())
                self.flushed_count = self.count
        finally:  # after a failed write the file holds the flushed_count messages of the last flush
            os.close(self._fd)
            self.closed = True

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
