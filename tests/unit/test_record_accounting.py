"""``hybrid_testbed.record_accounting``: the recorder's per-topic count of what it missed, from the publication
sequence numbers.  The expected counts come from the simulated publishers here (which messages each one sent,
which the test dropped), never from the accounting itself."""

from __future__ import annotations

import random

import pytest
from hybrid_testbed.record_accounting import TOPIC_COUNT_KEYS, RecordCounts, TopicCount, lost_text


def _deliver(writers: list[tuple[int, int]], drop: float, rng: random.Random, lead: int = 0
             ) -> tuple[list[int], int, int]:
    """Writers ``(first sequence the recorder can get, last)``, their messages interleaved at random (the first
    ``lead`` of the first writer before any other), each dropped with probability ``drop``; returns (the delivered
    sequence numbers, messages dropped after the first delivered one of each writer, messages before it)."""
    queues = [list(range(a, b + 1)) for a, b in writers]
    out: list[int] = []
    kept: list[list[int]] = [[] for _ in writers]
    for _ in range(lead):
        seq = queues[0].pop(0)
        out.append(seq)
        kept[0].append(seq)
    while any(queues):
        i = rng.choice([k for k, q in enumerate(queues) if q])
        seq = queues[i].pop(0)
        if rng.random() >= drop:
            out.append(seq)
            kept[i].append(seq)
    dropped = sum(k[-1] - k[0] + 1 - len(k) for k in kept if k)  # holes between a writer's first and last
    before = sum(k[0] - 1 for k in kept if k)
    return out, dropped, before


@pytest.mark.parametrize("seed", range(8))
def test_one_writer_gaps_and_late_start_are_counted_exactly(seed: int) -> None:
    rng = random.Random(seed)
    first = rng.randint(1, 300)  # a recorder started by hand mid-run
    seqs, dropped, before = _deliver([(first, first + 2000)], 0.05, rng)
    c = TopicCount()
    found = sum(c.update(s) for s in seqs)
    assert (c.received, c.gaps, c.before_start, c.restarts) == (len(seqs), dropped, before, 0)
    assert found == dropped and c.lost == dropped + before
    assert c.received + c.lost == seqs[-1]  # every message the writer sent up to the last one seen: counted


@pytest.mark.parametrize("seed", range(8))
def test_two_writers_far_apart_are_told_apart(seed: int) -> None:
    """A second writer (a foreign run's controller, a restarted one) starting at 1 while the first, already seen,
    is at 1000: its numbers form their own stream, no false gap on either."""
    rng = random.Random(seed)
    seqs, dropped, before = _deliver([(1000, 1500), (1, 200)], 0.02, rng, lead=5)
    c = TopicCount()
    for s in seqs:
        c.update(s)
    assert (c.gaps, c.before_start, c.restarts, len(c.streams)) == (dropped, before, 1, 2)
    assert c.as_dict()["streams"] == 2 and set(c.as_dict()) == set(TOPIC_COUNT_KEYS)


def test_latched_topic_does_not_count_what_came_before_and_no_sequence_is_counted_apart() -> None:
    c = TopicCount(latched=True)
    c.update(7)  # the last value of a latched topic, published before the recorder
    assert c.before_start == 6 and c.lost == 0
    c.update(None)
    c.update(0)
    assert (c.received, c.no_sequence, c.lost) == (3, 2, 0)
    c.update(10)  # 8 and 9 superseded by the keep-last-1 writer before the recorder acknowledged them: counted
    assert (c.gaps, c.gap_events, c.lost) == (2, 1, 0)
    plain = TopicCount()
    for s in (7, 10):  # the same numbers on a topic that is not latched: 6 before the start and 2 in a gap
        plain.update(s)
    assert (plain.before_start, plain.gaps, plain.lost) == (6, 2, 8)


def test_record_counts_sum_topics_and_unwritten() -> None:
    counts = RecordCounts(["/a", "/b", "/hybrid_design/design_id"], frozenset({"/hybrid_design/design_id"}))
    for s in (1, 2, 5):  # 2 lost
        counts.topics["/a"].update(s)
    counts.topics["/b"].update(4)  # 3 before the start
    counts.topics["/hybrid_design/design_id"].update(3)  # latched: not lost
    counts.not_written = 7
    assert counts.lost == 2 + 3 + 7 and counts.lost_by_topic() == {"/a": 2, "/b": 3}
    s = counts.summary("/hybrid_record", "x.mcap", "run-1")
    assert s["lost"] == 12 and s["received"] == 5 and not s["complete"] and s["run_id"] == "run-1"
    assert lost_text(counts) == "12 messages lost (/a: 2, /b: 3, not written after the write error: 7)"
    clean = RecordCounts(["/a"])
    clean.topics["/a"].update(1)
    assert clean.summary("/n", "y.mcap")["complete"] and clean.lost == 0


def test_default_output_names_cannot_collide() -> None:
    """The default file name has the time to the microsecond and the process id: two recorders started in the
    same second (the old name's resolution) get two files."""
    import calendar
    import os
    import re
    import time

    from hybrid_testbed.recorder_node import default_output

    before = time.time()
    name = default_output()
    m = re.fullmatch(r"hybrid_record_(\d{8}T\d{6})\.(\d{6})Z_(\d+)\.mcap", name)
    assert m and int(m.group(3)) == os.getpid(), name
    stamp = calendar.timegm(time.strptime(m.group(1), "%Y%m%dT%H%M%S")) + int(m.group(2)) * 1e-6  # UTC
    assert before - 1e-6 <= stamp <= time.time() + 1e-6
    later = name
    while later == name:  # the same process a moment later: another name too
        later = default_output()
    assert later > name
