"""The parameter table of the ``hybrid_record`` node (``hybrid-record``): one row per parameter it declares."""

from __future__ import annotations

from hybrid_common.params import RUN_ID_PARAM, Param

from hybrid_common import contract

from .mcap_writer import DEFAULT_RECORD_TOPICS

#: ``time_source`` values: the receive time on the node's clock, or the message's ``header.stamp``.
TIME_SOURCES = ("receive", "header")

RECORDER_PARAMETERS: tuple[Param, ...] = (
    Param("output", "", "MCAP file to write (parent directories are created; '' = "
          "hybrid_record_<UTC time, microseconds>Z_<pid>.mcap in the working directory).  The file is held with an "
          "exclusive lock while recording: a second recorder on the same file is refused (exit 2)."),
    Param("topics", list(DEFAULT_RECORD_TOPICS), "Contract topics to record (hybrid_common.contract names)."),
    Param("flush_every", 200, "Finish the chunk and flush the file after this many messages.", "messages",
          low=1, high=1_000_000),
    Param("flush_interval", 0.25, "... or after this many seconds, whichever comes first (a crash loses at most "
          "this much).", "s", low=0.001, high=3600.0),
    Param("time_source", "receive", "Log time of a message: its receive time (the middleware's, system clock; "
          "the node's clock when it runs on sim time), or its header.stamp (e.g. for lock-step sim-time runs).",
          choices=TIME_SOURCES),
    Param("fsync", False, "Also fsync the file at every flush."),
    Param("queue_depth", 10000, f"Keep-last depth of the subscriptions (the contract's is {contract.QOS_DEPTH}, "
          "hybrid_common.contract.QOS_DEPTH; a deeper reader history lets the middleware buffer while Python falls "
          "behind a fast run: 10 s at 1 kHz, about 3 MB; 2000 lost 16 % at 1 kHz under load 10, "
          "benchmarks/bench_recording.py; reliability and durability stay the contract's).", "messages",
          low=1, high=100_000),
    Param("summary_file", "", "JSON written at exit with what was received and lost per topic "
          "(hybrid_testbed.record_accounting.RECORD_SUMMARY_KEYS; '' = <output>.summary.json)."),
    RUN_ID_PARAM,
)
