"""hybrid_common.cdr against rclpy's own serializer (rclpy.serialization, the rmw's type support).

CDR leaves padding bytes undefined (rclpy's are uninitialised memory) and rclpy's buffer may carry trailing
bytes, so the checks are: rclpy decodes what we encode, and we decode what rclpy encodes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hybrid_common.cdr import CdrError, JointStateDecoder, JointStateTemplate, decode_joint_state, encode_joint_state
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState


def _msg(sec, nsec, frame, names, pos=(), vel=(), eff=()):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nsec, frame
    m.name, m.position, m.velocity, m.effort = list(names), list(pos), list(vel), list(eff)
    return m


CASES = [
    (12, 345, "ground", ["floor_1.position", "floor_12.velocity", "x"], [1.5, -2.25, 1e-300], [], []),
    (0, 0, "", [], [], [], []),
    (-3, 999999999, "ab", ["story_1.tendon", "story_2.brace"], [], [0.5], [7.0, -8.0]),
    (7, 1, "abc", ["a", "bb", "ccc", "dddd"], [1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]),
]


@pytest.mark.parametrize("case", CASES)
def test_rclpy_reads_what_the_encoder_wrote(case):
    back = deserialize_message(encode_joint_state(*case), JointState)
    sec, nsec, frame, names, pos, vel, eff = case
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (sec, nsec, frame)
    assert list(back.name) == names
    for got, want in ((back.position, pos), (back.velocity, vel), (back.effort, eff)):
        np.testing.assert_array_equal(np.asarray(got, dtype=float), np.asarray(want, dtype=float))


@pytest.mark.parametrize("case", CASES)
def test_decoder_reads_what_rclpy_wrote(case):
    d = decode_joint_state(serialize_message(_msg(*case)))
    sec, nsec, frame, names, pos, vel, eff = case
    assert (d.sec, d.nanosec, d.frame_id, d.names) == (sec, nsec, frame, names)
    for got, want in ((d.position, pos), (d.velocity, vel), (d.effort, eff)):
        np.testing.assert_array_equal(got, np.asarray(want, dtype=float))


def test_template_encodes_like_rclpy():
    names = [f"story_{i}.tendon" for i in range(1, 6)]
    tpl = JointStateTemplate("", names, "effort")
    rng = np.random.default_rng(1)
    for k in range(3):
        eff = rng.normal(size=5) * 1e3
        data = tpl.encode(k, 1000 * k + 7, eff)
        assert data == encode_joint_state(k, 1000 * k + 7, "", names, effort=eff)
        back = deserialize_message(data, JointState)
        assert (back.header.stamp.sec, back.header.stamp.nanosec, list(back.name)) == (k, 1000 * k + 7, names)
        np.testing.assert_array_equal(np.asarray(back.effort), eff)
        assert len(back.position) == 0 and len(back.velocity) == 0


def test_sensor_fast_path_and_fallback():
    names = [f"floor_{i}.position" for i in range(1, 4)]
    dec = JointStateDecoder("ground", names)
    y = np.array([0.1, -0.2, 0.3])
    for data in (serialize_message(_msg(4, 5, "ground", names, y)), encode_joint_state(4, 5, "ground", names, y)):
        sec, nsec, pos = dec.fast(data)
        assert (sec, nsec) == (4, 5)
        np.testing.assert_array_equal(pos, y)
    # any other layout (order, names, extra velocity, frame) is not taken by the fast path
    assert dec.fast(serialize_message(_msg(4, 5, "ground", names[::-1], y))) is None
    assert dec.fast(serialize_message(_msg(4, 5, "ground", names, y, vel=[1.0, 2.0, 3.0]))) is None
    assert dec.fast(serialize_message(_msg(4, 5, "base", names, y))) is None


def test_effort_fast_path():
    names = ["story_1.brace", "story_2.tendon"]
    dec = JointStateDecoder("", names, "effort")
    u = np.array([12.5, -3.0])
    for data in (serialize_message(_msg(9, 8, "", names, eff=u)), JointStateTemplate("", names).encode(9, 8, u)):
        sec, nsec, eff = dec.fast(data)
        assert (sec, nsec) == (9, 8)
        np.testing.assert_array_equal(eff, u)
    assert dec.fast(serialize_message(_msg(9, 8, "", names, pos=u, eff=u))) is None


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x00\x00\x00\x00" + b"\x00" * 20,
                                  b"\x00\x01\x00\x00" + b"\x01\x00\x00\x00" * 2 + b"\xff\xff\xff\x7f"])
def test_malformed_messages_raise(data):
    with pytest.raises(CdrError):
        decode_joint_state(data)


def test_truncated_message_raises():
    data = encode_joint_state(1, 2, "ground", ["a", "b"], [1.0, 2.0], [], [3.0])
    for cut in range(0, len(data) - 1):
        with pytest.raises(CdrError):
            decode_joint_state(data[:cut])


def _diagnostic(sec, nsec, frame, statuses):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    m = DiagnosticArray()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nsec, frame
    for level, name, message, hw, values in statuses:
        st = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hw)
        st.values = [KeyValue(key=k, value=v) for k, v in values]
        m.status.append(st)
    return m


DIAGNOSTIC_CASES = [
    (5, 6, "", [(0, "/active_controller", "running", "design-1", [("state", "running"), ("count.valid", "12345")])]),
    (0, 0, "x", []),
    (-1, 999999999, "structure", [(1, "a", "", "", []), (2, "bb", "warn: Ümlaut é", "hw", [("", ""), ("k", "vvv")]),
                                  (3, "ccc", "m" * 7, "", [(f"key_{i}", "v" * (i % 5)) for i in range(70)])]),
]


@pytest.mark.parametrize("case", DIAGNOSTIC_CASES)
def test_diagnostic_array_encoder_against_rclpy(case):
    from diagnostic_msgs.msg import DiagnosticArray
    from hybrid_common.cdr import StatusEntry, encode_diagnostic_array

    sec, nsec, frame, statuses = case
    data = encode_diagnostic_array(sec, nsec, frame, [StatusEntry(*st) for st in statuses])
    back = deserialize_message(data, DiagnosticArray)
    assert back == _diagnostic(*case)
    # rclpy's own bytes have the same length and the same content wherever CDR defines it (padding aside, the
    # strings and counts sit at the same offsets: decoding ours gave the same message)
    assert len(serialize_message(_diagnostic(*case))) == len(data)


def test_diagnostic_level_must_be_a_byte():
    from hybrid_common.cdr import StatusEntry, encode_diagnostic_array

    with pytest.raises(ValueError, match="level: must be 0-255"):
        encode_diagnostic_array(0, 0, "", [StatusEntry(256, "n", "", "", [])])
