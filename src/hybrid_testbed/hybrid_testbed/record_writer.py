"""The writer thread of ``hybrid-record`` (ROS-free): the executor's callbacks only queue the CDR bytes; a thread
writes them to the MCAP file (:class:`hybrid_testbed.mcap_writer.McapRecorder`), compresses and flushes.

Why a thread: finishing a chunk (zstd) and writing it takes milliseconds, during which a recorder writing on the
executor thread takes no message; at 1 kHz the publishers' history (the contract's keep-last depth) overflows in
bursts and messages are lost.  The compression releases the GIL, so the executor keeps taking messages meanwhile.
A write error (disk full) ends the thread with :attr:`RecordWriter.error` set; ``counts.written`` is then what the
file holds (the messages flushed before), and the messages of the unfinished chunk, the one being written and those
queued or arriving after it are counted in :attr:`hybrid_testbed.record_accounting.RecordCounts.not_written`.
"""

from __future__ import annotations

import queue
import threading

from .mcap_writer import McapRecorder, RecordingError
from .record_accounting import RecordCounts

#: One queued message: ``(topic, type_name, cdr_bytes, log_time_ns, publish_time_ns)``.
Item = tuple[str, str, bytes, int, int]


class RecordWriter:
    """Writes queued messages to ``recorder`` on its own thread; ``counts.written`` / ``not_written`` follow."""

    def __init__(self, recorder: McapRecorder, counts: RecordCounts, flush_interval: float) -> None:
        self.recorder, self.counts = recorder, counts
        self.flush_interval = float(flush_interval)
        self.error = ""  # the write error that stopped the thread ('' = none)
        self._queue: queue.SimpleQueue[Item | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="hybrid_record_writer", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def put(self, item: Item) -> None:
        """Queue one message (from an executor callback: no I/O here)."""
        if self.error:
            self.counts.not_written += 1
        else:
            self._queue.put(item)

    def _run(self) -> None:
        rec, get = self.recorder, self._queue.get
        timeout = min(self.flush_interval, 0.5)
        try:
            while True:
                try:
                    item = get(timeout=timeout)
                except queue.Empty:  # nothing for a while: flush what is pending
                    rec.maybe_flush()
                    continue
                if item is None:
                    return
                rec.write_raw(*item)
                self.counts.written += 1
        except RecordingError as exc:
            self.error = str(exc)
            # the file holds what was flushed: the rest of the chunk and the message being written are lost too
            held = self.recorder.flushed_count
            self.counts.not_written += self.counts.written - held + 1
            self.counts.written = held
            self._drop_queued()

    def _drop_queued(self) -> None:
        """After a write error: what is queued is lost (counted)."""
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not None:
                self.counts.not_written += 1

    def stop(self) -> None:
        """Write everything queued, then end the thread (the caller closes the recorder)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._drop_queued()  # put after the thread ended on a write error

    @property
    def backlog(self) -> int:
        """Messages queued, not yet written."""
        return self._queue.qsize()
