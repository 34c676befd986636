"""ROS-free tests of the DAQ protocol (:mod:`structure_sim.daq_codec`, ``daq_receiver``, ``daq_channels``):
datagram round trip and layout, decode of random and mutated bytes (never anything but DecodeError), sequencing
of lost / duplicated / reordered / corrupt datagrams,
channel maps (default order, YAML, scale/offset, validation)."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hybrid_common.model import load_model
from structure_sim.daq_channels import ChannelMap, ChannelMapError, load_channel_map, response_names
from structure_sim.daq_codec import (
    ACTUATOR_FRAME,
    DECODE_REASONS,
    MAGIC,
    NO_REF,
    SENSOR_FRAME,
    SEQ_MOD,
    DecodeError,
    decode,
    encode,
    load_key,
    new_link_id,
)
from structure_sim.daq_network import is_loopback
from structure_sim.daq_receiver import Receiver

MODEL = load_model("lab-5story-si")


def test_round_trip_and_layout() -> None:
    vals = [1.5, -2.25, 1e-300, 3.0e8]
    data = encode(SENSOR_FRAME, 7, 0.125, vals, link=0xDEADBEEF)
    assert len(data) == 32 + 8 * len(vals)
    # the documented layout (version 2), byte by byte
    assert data[:4] == MAGIC == b"HSDQ"
    assert struct.unpack_from("<BBHIIId", data, 4) == (2, SENSOR_FRAME, 4, 0xDEADBEEF, 7, 0, 0.125)
    assert struct.unpack_from("<4d", data, 28) == tuple(vals)
    assert struct.unpack_from("<I", data, 60)[0] == zlib.crc32(data[:60])
    f = decode(data)
    assert (f.type, f.seq, f.timestamp, f.values, f.ref_seq, f.link) == (SENSOR_FRAME, 7, 0.125, tuple(vals), 0,
                                                                          0xDEADBEEF)
    a = decode(encode(ACTUATOR_FRAME, SEQ_MOD - 1, 2.0, [], ref_seq=5))
    assert (a.type, a.seq, a.values, a.ref_seq) == (ACTUATOR_FRAME, SEQ_MOD - 1, (), 5)
    assert decode(encode(ACTUATOR_FRAME, 0, 0.0, [1.0])).ref_seq == NO_REF


@pytest.mark.parametrize("bad", [dict(frame_type=3), dict(seq=-1), dict(seq=SEQ_MOD), dict(values=[np.nan]),
                                 dict(timestamp=np.inf), dict(values=[0.0] * 5000)])
def test_encode_refuses_invalid(bad: dict) -> None:
    kw = dict(frame_type=SENSOR_FRAME, seq=0, timestamp=0.0, values=[1.0]) | bad
    with pytest.raises(ValueError):
        encode(**kw)


def _expect_reason(data: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as exc:
        decode(data)
    assert exc.value.reason == reason, exc.value


def test_decode_errors_named() -> None:
    good = encode(SENSOR_FRAME, 1, 0.5, [1.0, 2.0])
    _expect_reason(good[:31], "short")
    _expect_reason(b"XXXX" + good[4:], "magic")
    _expect_reason(good[:4] + b"\x01" + good[5:], "version")
    _expect_reason(good[:5] + b"\x09" + good[6:], "type")
    _expect_reason(good + b"\x00", "length")
    _expect_reason(good[:-8], "length")
    _expect_reason(good[:30] + bytes([good[30] ^ 1]) + good[31:], "checksum")
    body = struct.pack("<4sBBHIIId", MAGIC, 2, 1, 1, 9, 0, 0, float("nan")) + struct.pack("<d", 1.0)
    _expect_reason(body + struct.pack("<I", zlib.crc32(body)), "timestamp")
    body = struct.pack("<4sBBHIIId", MAGIC, 2, 1, 1, 9, 0, 0, 0.0) + struct.pack("<d", float("inf"))
    _expect_reason(body + struct.pack("<I", zlib.crc32(body)), "value")


def test_fuzz_random_and_mutated_bytes_never_crash() -> None:
    """Property-style: random datagrams and single/multi-byte mutations of valid ones only ever give a Frame
    or a DecodeError with a known reason; every mutation of a valid frame is detected (CRC32)."""
    rng = np.random.default_rng(20240611)
    good = encode(SENSOR_FRAME, 123, 4.5, rng.standard_normal(24))
    for _ in range(3000):
        n = int(rng.integers(0, 300))
        data = rng.bytes(n)
        if n >= 4 and rng.random() < 0.5:
            data = MAGIC + data[4:]  # get past the magic check more often
        try:
            f = decode(data)
        except DecodeError as exc:
            assert exc.reason in DECODE_REASONS
        else:
            assert f.type in (SENSOR_FRAME, ACTUATOR_FRAME)
    for _ in range(3000):
        b = bytearray(good)
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(len(b)))] ^= int(rng.integers(1, 256))
        if bytes(b) == good:
            continue
        with pytest.raises(DecodeError):
            decode(bytes(b))
    for cut in range(len(good)):
        with pytest.raises(DecodeError):
            decode(good[:cut])
    for junk in (b"", None, 12, "text", memoryview(good)[:3]):
        with pytest.raises(DecodeError):
            decode(junk)  # type: ignore[arg-type]


def _frames(seqs: list[int], n: int = 2, link: int = 0, key: bytes | None = None) -> list[bytes]:
    return [encode(SENSOR_FRAME, s % SEQ_MOD, s * 0.01, [float(s)] * n, link=link, key=key) for s in seqs]


def _deliver(rx: Receiver, datagrams: list[bytes]) -> list[int]:
    return [f.seq for d in datagrams if (f := rx.feed(d)) is not None]


def test_receiver_lost_duplicated_reordered_corrupt() -> None:
    rx = Receiver(SENSOR_FRAME, n_channels=2)
    good = _frames([0, 1, 2, 3, 5, 4, 6, 6, 9, 7, 10])
    corrupt = bytearray(_frames([11])[0])
    corrupt[-1] ^= 0xFF
    wrong_count = _frames([12], n=3)[0]
    wrong_type = encode(ACTUATOR_FRAME, 13, 0.0, [0.0, 0.0])
    got = _deliver(rx, [*good, bytes(corrupt), wrong_count, wrong_type, *_frames([14, 2])])
    assert got == [0, 1, 2, 3, 5, 6, 9, 10, 14]
    c = rx.counters
    assert c.duplicated == 2  # second 6, late 2 (seen before)
    assert c.reordered == 2  # 4 and 7 came late
    assert c.lost == 4  # 8, 11, 12, 13 never arrived intact (4 and 7 moved to reordered)
    assert c.corrupt["checksum"] == 1 and c.corrupt_total == 1
    assert c.wrong_count == 1 and c.wrong_type == 1
    assert c.received == 16 and c.accepted == 9 and c.dropped == 7


def test_receiver_wraparound_and_restart() -> None:
    rx = Receiver(SENSOR_FRAME, window=16)
    got = _deliver(rx, _frames([SEQ_MOD - 2, SEQ_MOD - 1, SEQ_MOD + 1, SEQ_MOD]))
    assert got == [SEQ_MOD - 2, SEQ_MOD - 1, 1]
    assert rx.counters.reordered == 1 and rx.counters.lost == 0
    rx = Receiver(SENSOR_FRAME, window=16, max_gap=8)
    # the sender restarted from 0 with a new link id: 3 in-order frames of it confirm
    got = _deliver(rx, _frames([1000, 1001], link=7) + _frames([0, 1, 2, 3, 3], link=8))
    assert got == [1000, 1001, 2, 3] and rx.link == 8
    c = rx.counters
    assert (c.restarts, c.resyncs, c.unconfirmed, c.duplicated, c.lost) == (1, 0, 2, 1, 0)
    # from now on the old link's frames are replays, whatever their numbers
    assert _deliver(rx, _frames([1002, 1003, 1004, 1005], link=7)) == [] and c.replayed == 4
    # the same link going back beyond the window (no restart without a new link id) is a replay too
    assert _deliver(rx, _frames(list(range(4, 41)) + [0, 1, 2, 3, 4, 5], link=8)) == list(range(4, 41))
    assert c.replayed == 4 + 6 and c.restarts == 1


def test_receiver_replay_burst_of_the_live_link_is_not_a_restart() -> None:
    """50 old frames of the live link sent in one burst between two live frames (consecutive, in order among
    themselves: what an old receiver took as a restart) are refused; the live stream goes on."""
    rx = Receiver(SENSOR_FRAME, 2, resync_frames=3)
    live = list(range(5000, 5100))
    stream = _frames(live[:50], link=0x1234) + _frames(list(range(100, 150)), link=0x1234) \
        + _frames(live[50:], link=0x1234)
    assert _deliver(rx, stream) == live
    c = rx.counters
    assert (c.replayed, c.restarts, c.resyncs, c.unconfirmed, c.lost) == (50, 0, 0, 0, 0)


def test_receiver_bound_to_its_first_link() -> None:
    """``accept_new_links=False`` (the DAQ's actuator side): another sender on the same address, with its own
    link id and in-order numbers, is never obeyed."""
    rx = Receiver(ACTUATOR_FRAME, 1, accept_new_links=False)
    mine = [encode(ACTUATOR_FRAME, s, 0.0, [0.0], s, link=11) for s in range(5)]
    other = [encode(ACTUATOR_FRAME, s, 0.0, [1500.0], s, link=12) for s in range(100)]
    assert [f.seq for d in mine[:3] + other + mine[3:] if (f := rx.feed(d)) is not None] == list(range(5))
    assert rx.counters.foreign_link == 100 and rx.counters.restarts == 0 and rx.link == 11


def test_authenticated_link(tmp_path) -> None:
    """HMAC-SHA256 tag: the right key decodes; no tag, another key's tag, or a tampered datagram re-checksummed
    (so the CRC is right) is dropped, counted by reason; the tag is HMAC-SHA256 of the first 32 + 8 n bytes."""
    import hashlib
    import hmac

    key, other = b"k" * 32, b"x" * 32
    data = encode(SENSOR_FRAME, 3, 0.5, [1.0, 2.0], key=key, link=5)
    assert len(data) == 32 + 16 + 32 and data[48:] == hmac.new(key, data[:48], hashlib.sha256).digest()
    assert decode(data, key).values == (1.0, 2.0)
    body = bytearray(data[:44])
    body[28:36] = struct.pack("<d", 1500.0)  # forged value, valid CRC, old tag
    forged = bytes(body) + struct.pack("<I", zlib.crc32(bytes(body))) + data[48:]
    rx = Receiver(SENSOR_FRAME, 2, key=key)
    sent = [encode(SENSOR_FRAME, 4, 0.5, [1.0, 2.0]), encode(SENSOR_FRAME, 4, 0.5, [1.0, 2.0], key=other), forged]
    assert _deliver(rx, sent + _frames([5, 6], key=key)) == [5, 6]
    assert rx.counters.corrupt["unauthenticated"] == 1 and rx.counters.corrupt["forged"] == 2
    with pytest.raises(DecodeError) as exc:
        decode(data)  # a receiver without the key: the tag makes the length wrong
    assert exc.value.reason == "length" and "authentication tag" in str(exc.value)
    (tmp_path / "k").write_text("  " + "ab" * 16 + "\n")
    assert load_key(str(tmp_path / "k")) == b"ab" * 16
    (tmp_path / "short").write_text("abc")
    for path in (tmp_path / "short", tmp_path / "missing"):
        with pytest.raises(ValueError, match="daq_key_file"):
            load_key(str(path), "daq_key_file")


def test_link_ids_random_non_zero_uint32() -> None:
    ids = {new_link_id() for _ in range(200)}
    assert len(ids) > 190 and all(0 < i < SEQ_MOD for i in ids)


def test_receiver_replayed_and_forged_frames_never_delivered() -> None:
    """Live stream 100.. interleaved with replayed old frames (5, 6, 7, ...) and forged far-ahead numbers: only
    the live frames are delivered, nothing inflates ``lost``."""
    rx = Receiver(SENSOR_FRAME, 2, window=64, max_gap=16, resync_frames=3)
    stream: list[int] = []
    for i in range(50):
        stream += [100 + i, 5 + 2 * i, 6 + 2 * i]  # two consecutive replayed frames between live ones
        if i % 10 == 0:
            stream += [100 + i + 10_000, 2**31 + i]  # forged jumps
    got = _deliver(rx, _frames(stream))
    assert got == list(range(100, 150))
    c = rx.counters
    assert c.lost == 0 and c.resyncs == 0 and c.accepted == 50
    assert c.unconfirmed + c.reordered + c.duplicated + c.replayed == len(stream) - 50


def test_receiver_forward_resync_counts_the_gap() -> None:
    rx = Receiver(SENSOR_FRAME, 2, window=1024, max_gap=16, resync_frames=3)
    got = _deliver(rx, _frames([0, 1, 2, 500, 501, 502, 503]))  # an outage of 497 frames, then in order
    assert got == [0, 1, 2, 502, 503]
    c = rx.counters
    assert c.resyncs == 1 and c.unconfirmed == 2 and c.lost == 502 - 3 - 2  # 3..499 skipped, 500/501 unconfirmed


def test_receiver_random_faults_exact_counts() -> None:
    """Random drop/duplicate/swap of a stream: the delivered sequence is strictly increasing and the counts add up."""
    rng = np.random.default_rng(5)
    seqs = list(range(2000))
    out: list[int] = []
    dropped, dups, swaps = 0, 0, 0
    i = 0
    while i < len(seqs):
        u = rng.random()
        if u < 0.05 and i < len(seqs) - 2:
            dropped += 1
        elif u < 0.10:
            out += [seqs[i], seqs[i]]
            dups += 1
        elif u < 0.15 and i < len(seqs) - 2:
            out += [seqs[i + 1], seqs[i]]
            swaps += 1
            i += 1
        else:
            out.append(seqs[i])
        i += 1
    rx = Receiver(SENSOR_FRAME, 2)
    got = _deliver(rx, _frames(out))
    assert all(b > a for a, b in zip(got, got[1:]))
    c = rx.counters
    assert (c.lost, c.duplicated, c.reordered) == (dropped, dups, swaps)
    assert len(got) == len(seqs) - dropped - swaps


def test_default_channel_map_order_and_round_trip() -> None:
    cmap = ChannelMap.default(MODEL)
    names = [c.signal for c in cmap.sensors]
    assert names == [*MODEL.sensor_names, "ground.acceleration", *response_names(5)]
    assert [c.signal for c in cmap.actuators] == [a.name for a in MODEL.actuators]
    assert cmap.n_sensor == 8 + 1 + 15 and cmap.n_actuator == 5 and cmap.has_response
    y, q, qd, acc = np.arange(8.0), np.arange(5.0) + 10, np.arange(5.0) + 20, np.arange(5.0) + 30
    raw = cmap.sensors_to_raw(y, -0.5, q, qd, acc)
    np.testing.assert_array_equal(raw, np.concatenate([y, [-0.5], q, qd, acc]))  # identity scaling
    s = cmap.sensors_from_raw(raw)
    np.testing.assert_array_equal(s.y, y)
    assert s.ground == -0.5
    np.testing.assert_array_equal(s.abs_acc, acc)
    bare = ChannelMap.default(MODEL, with_response=False)
    assert bare.n_sensor == 9 and not bare.has_response and bare.sensors_from_raw(np.zeros(9)).q is None


def test_channel_map_yaml_scaling(tmp_path) -> None:
    path = tmp_path / "map.yaml"
    path.write_text("""
sensor_frame:
  channels: 12
  map:
    - {channel: 11, signal: ground.acceleration, scale: 9.80665}    # accelerometer in g
""" + "".join(f"    - {{channel: {i}, signal: {n}, scale: 0.001, offset: 0.5}}\n"
              for i, n in enumerate(MODEL.sensor_names)) + """
actuator_frame:
  - {signal: story_1.tendon, scale: 100.0}        # 100 N per volt
  - story_2.tendon
  - story_3.tendon
  - {signal: story_4.tendon, offset: -10.0}
  - {signal: story_5.tendon, channel: 6}
""")
    cmap = load_channel_map(path, MODEL)
    assert cmap.n_sensor == 12 and cmap.n_actuator == 7 and not cmap.has_response
    raw = np.zeros(12)
    raw[:8] = np.arange(8.0) * 1000
    raw[11] = 0.1
    s = cmap.sensors_from_raw(raw)
    np.testing.assert_allclose(s.y, np.arange(8.0) + 0.5)
    assert s.ground == pytest.approx(0.980665)
    np.testing.assert_allclose(cmap.sensors_to_raw(s.y, s.ground), raw, atol=1e-9)
    a = cmap.actuators_to_raw([100.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(a, [1.0, 2.0, 3.0, 14.0, 0.0, 0.0, 5.0])
    np.testing.assert_allclose(cmap.actuators_from_raw(a), [100.0, 2.0, 3.0, 4.0, 5.0])
    assert load_channel_map(path, MODEL).to_dict() == ChannelMap.from_dict(cmap.to_dict(), MODEL).to_dict()


@pytest.mark.parametrize("data, fragment", [
    ({"sensor_frame": ["floor_1.position"], "actuator_frame": []}, "no channel for"),
    ({"sensor_frame": [*MODEL.sensor_names, "ground.acceleration", "response.floor_1.position"],
      "actuator_frame": [a.name for a in MODEL.actuators]}, "all or none"),
    ({"sensor_frame": [*MODEL.sensor_names, "ground.acceleration", "floor_9.position"],
      "actuator_frame": []}, "unknown signal"),
    ({"sensor_frame": [{"signal": n, "channel": 0} for n in [*MODEL.sensor_names, "ground.acceleration"]],
      "actuator_frame": []}, "used twice"),
    ({"sensor_frame": [*MODEL.sensor_names, {"signal": "ground.acceleration", "scale": 0}],
      "actuator_frame": [a.name for a in MODEL.actuators]}, "non-zero"),
    ({"sensor_frame": {"channels": 3, "map": [*MODEL.sensor_names, "ground.acceleration"]},
      "actuator_frame": [a.name for a in MODEL.actuators]}, "channels must be"),
    ({"sensors": []}, "unknown key"),
    ([1, 2], "expected a mapping"),
])
def test_channel_map_validation(data, fragment: str) -> None:
    with pytest.raises(ChannelMapError, match=fragment):
        ChannelMap.from_dict(data, MODEL)


def test_loopback_check() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("127.3.4.5") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.10") and not is_loopback("daq.example.org")
