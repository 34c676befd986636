"""The parameter table of the ``hybrid_record`` node (``hybrid-record``): one row per parameter it declares."""

from __future__ import annotations

from hybrid_common.params import Param

from .mcap_writer import DEFAULT_RECORD_TOPICS

#: ``time_source`` values: the receive time on the node's clock, or the message's ``header.stamp``.
TIME_SOURCES = ("receive", "header")

RECORDER_PARAMETERS: tuple[Param, ...] = (
    Param("output", "", "MCAP file to write (parent directories are created; '' = hybrid_record_<UTC time>.mcap "
          "in the working directory)."),
    Param("topics", list(DEFAULT_RECORD_TOPICS), "Contract topics to record (hybrid_common.contract names)."),
    Param("flush_every", 200, "Finish the chunk and flush the file after this many messages.", "messages",
          low=1, high=1_000_000),
    Param("flush_interval", 0.25, "... or after this many seconds, whichever comes first (a crash loses at most "
          "this much).", "s", low=0.001, high=3600.0),
    Param("time_source", "receive", "Log time of a message: its receive time on the node's clock, or its "
          "header.stamp (e.g. for lock-step sim-time runs).", choices=TIME_SOURCES),
    Param("fsync", False, "Also fsync the file at every flush."),
    Param("queue_depth", 10, "Keep-last depth of the subscriptions (the contract's is 10; a deeper history lets "
          "the middleware buffer while Python falls behind a fast run; reliability and durability stay the "
          "contract's).", "messages", low=1, high=100_000),
)
