"""The hot path's log lines (:class:`hybrid_common.deferred_log.DeferredLog`): written later, in order, throttled
per calling line as rclpy's ``throttle_duration_sec`` is, the overflow counted and said (its cost against rclpy's
logger: ``benchmarks/bench_hot_path_log.py``)."""

from __future__ import annotations

import threading
import time

import pytest
from hybrid_common.deferred_log import DeferredLog

pytestmark = pytest.mark.unit


class Recorder:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str) -> None:
        self.lines.append(("error", message))


def test_lines_are_written_at_flush_in_order_with_their_level() -> None:
    out = Recorder()
    log = DeferredLog(out)
    log.info("a")
    log.warning("b")
    log.error("c")
    assert out.lines == []  # nothing written on the calling thread
    log.flush()
    assert out.lines == [("info", "a"), ("warning", "b"), ("error", "c")]
    log.flush()
    assert len(out.lines) == 3


def test_throttle_keeps_the_first_line_per_calling_line_within_the_duration() -> None:
    out = Recorder()
    log = DeferredLog(out)
    for i in range(5):
        log.warning(f"x{i}", throttle_duration_sec=0.2)  # one calling line
        log.warning(f"y{i}", throttle_duration_sec=0.2)  # another
    time.sleep(0.25)
    log.warning("x-late", throttle_duration_sec=0.2)
    for i in range(3):
        log.info(f"z{i}")  # not throttled
    log.flush()
    assert [m for _lvl, m in out.lines] == ["x0", "y0", "x-late", "z0", "z1", "z2"]
    assert log.throttled == 8


def test_a_full_queue_loses_the_oldest_lines_counted_and_said() -> None:
    out = Recorder()
    log = DeferredLog(out, lines=4)
    for i in range(10):
        log.info(str(i))
    log.flush()
    assert log.dropped == 6
    assert out.lines[0][0] == "warning" and "6 log line(s)" in out.lines[0][1]
    assert [m for _lvl, m in out.lines[1:]] == ["6", "7", "8", "9"]
    log.info("10")
    log.flush()
    assert out.lines[-1] == ("info", "10") and len(out.lines) == 6  # the loss is said once


def test_lines_from_a_hot_thread_flushed_by_another_are_all_written_once_in_order() -> None:
    out = Recorder()
    log = DeferredLog(out, lines=100_000)
    done = threading.Event()

    def hot() -> None:
        for i in range(20_000):
            log.info(str(i))
        done.set()

    t = threading.Thread(target=hot)
    t.start()
    while not done.is_set():
        log.flush()
    t.join()
    log.flush()
    assert [int(m) for _lvl, m in out.lines] == list(range(20_000))



def test_rclpy_takes_every_severity_from_a_flush() -> None:
    """rclpy keys a call site by file and line and raises when one site logs two severities: the flush writes each
    severity from a line of its own."""
    import rclpy.logging

    logger = rclpy.logging.get_logger("deferred_log_severities")
    logger.set_level(rclpy.logging.LoggingSeverity.INFO)  # every severity enabled (rclpy checks the call site then)
    log = DeferredLog(logger, lines=4)
    for _ in range(2):
        log.info("i")
        log.warning("w")
        log.error("e")
        log.flush()
    for i in range(6):
        log.info(str(i))
    log.flush()  # the loss said, as a warning
    assert log.dropped == 2
