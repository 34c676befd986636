"""The lock-step start handshake's bookkeeping (``structure_sim.plant_messages.StartHandshake``), by hand: sample 0
is repeated at each tick until this run's answer, answers to its copies after that one are extra (dropped by the
plant), and without an answer the handshake ends at its timeout, once."""

from __future__ import annotations

from structure_sim.plant_messages import StartHandshake


def test_repeats_until_answered_then_extra_answers_counted() -> None:
    hs = StartHandshake(0.05, 10.0)
    assert hs.due(0.0) == "" and not hs.extra((0, 0)) and not hs.answer((0, 0))  # not started: nothing
    hs.begin((0, 0), 100.0)
    assert [hs.due(100.0 + 0.05 * i) for i in (1, 2, 3)] == ["repeat"] * 3 and hs.repeats == 3
    assert not hs.answer((0, 10_000_000))  # another sample's stamp is not the handshake's answer
    assert not hs.extra((0, 0))  # before the answer a copy's answer is the answer, not an extra one
    assert hs.answer((0, 0)) and hs.answered and not hs.active
    assert not hs.answer((0, 0))  # once
    assert hs.due(100.2) == "" and hs.repeats == 3  # no more repeats
    assert hs.extra((0, 0)) and hs.extra((0, 0)) and hs.extra_answers == 2
    assert not hs.extra((0, 10_000_000)) and hs.extra_answers == 2
    assert hs.as_dict() == {"repeat_period": 0.05, "repeats": 3, "answered": True, "extra_answers": 2}


def test_unanswered_handshake_ends_once_at_its_timeout() -> None:
    hs = StartHandshake(0.05, 0.6)
    hs.begin((0, 0), 5.0)
    assert hs.due(5.55) == "repeat" and hs.due(5.61) == "timeout" and not hs.active
    assert hs.due(5.65) == "" and hs.repeats == 1
    assert not hs.answer((0, 0)) and not hs.answered  # a late answer is an ordinary late command
    assert not hs.extra((0, 0)) and hs.extra_answers == 0
