"""The controller's serialized templates (hipbi_ros.nodes.wire) against rclpy's messages."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from hipbi_ros.nodes import conversions as conv
from hipbi_ros.nodes import wire

PANDA = [f"panda_joint{i}" for i in range(1, 8)]

doubles = st.floats(allow_nan=False, width=64)
# Stamps from 0 to just below the int32 seconds limit of builtin_interfaces/Time.
stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 10**9 + 999_999_999)


def vec(n):
    return st.lists(doubles, min_size=n, max_size=n).map(np.array)


@settings(max_examples=300, deadline=None)
@given(q=vec(7), qd=vec(7), a=vec(7), stamp=stamps,
       dt=st.sampled_from([1e-3, 2e-3, 5e-3, 0.01, 1.0 / 3.0]))
def test_reference_template_is_the_reference_message(q, qd, a, stamp, dt):
    rw = wire.ReferenceWire(PANDA, dt)
    got = deserialize_message(rw.serialize(q, qd, a, stamp), JointTrajectory)
    assert got == conv.reference_msg(PANDA, q, qd, a, stamp, dt)
    # Bit for bit in the values (== above treats 0.0 and -0.0 alike).
    p = got.points[0]
    for field, want in ((p.positions, q), (p.velocities, qd), (p.accelerations, a)):
        assert np.asarray(field).tobytes() == np.asarray(want, float).tobytes()


@settings(max_examples=300, deadline=None)
@given(x=vec(7))
def test_command_template_is_the_command_message(x):
    cw = wire.CommandWire(PANDA)
    got = deserialize_message(cw.serialize(x), Float64MultiArray)
    assert got == wire.command_msg(PANDA, x)
    assert got.layout.dim[0].label == ",".join(PANDA)
    assert np.asarray(got.data).tobytes() == x.tobytes()


def test_templates_are_reused_and_keep_nothing_from_before():
    """Each call rewrites every value: a later message holds none of an earlier one's."""
    names = ["x", "y"]
    cw, rw = wire.CommandWire(names), wire.ReferenceWire(names, 0.02)
    for k in range(5):
        v = np.array([k, -k], float)
        cmd = deserialize_message(cw.serialize(v), Float64MultiArray)
        ref = deserialize_message(rw.serialize(v, 2 * v, 3 * v, 10**9 * k + 7), JointTrajectory)
        assert list(cmd.data) == [k, -k]
        assert list(ref.points[0].accelerations) == [3 * k, -3 * k]
        assert (ref.header.stamp.sec, ref.header.stamp.nanosec) == (k, 7)
        assert ref.joint_names == names and ref.points[0].time_from_start.nanosec == 20_000_000


def test_serialized_bytes_are_a_copy():
    cw = wire.CommandWire(PANDA)
    first = cw.serialize(np.ones(7))
    cw.serialize(np.zeros(7))
    assert list(deserialize_message(first, Float64MultiArray).data) == [1.0] * 7


def test_locate_refuses_a_missing_or_repeated_pattern():
    with pytest.raises(wire.WireError, match="0 times"):
        wire.locate(b"abcdef", b"xy", "f")
    with pytest.raises(wire.WireError, match="more than 1"):
        wire.locate(b"xyabxy", b"xy", "f")
    assert wire.locate(b"abxyab", b"xy", "f") == 2


def test_template_refuses_a_message_without_its_sentinels():
    msg = wire.command_msg(PANDA, np.zeros(7))
    with pytest.raises(wire.WireError, match="data"):
        wire.Template(msg, {"data": np.arange(7.0) + 0.5})


def test_wrong_length_values_raise():
    cw = wire.CommandWire(PANDA)
    with pytest.raises(ValueError):
        cw.serialize(np.zeros(6))


def test_rclpy_padding_is_why_bytes_are_not_compared():
    """rclpy leaves CDR padding uninitialised (seen: 4 bytes before the doubles differ
    between two serializations of one message); the templates are compared as messages."""
    msg = wire.command_msg(PANDA, np.arange(7.0))
    blobs = {serialize_message(msg) for _ in range(50)}
    decoded = [deserialize_message(b, Float64MultiArray) for b in blobs]
    assert all(d == msg for d in decoded)


def test_templates_have_the_exact_cdr_size_strict_readers_expect():
    """rosbags (hipbi-bag, the recorder's readers) refuses a CDR buffer with trailing bytes,
    which rclpy's serialize_message adds; the templates end at the last field."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    x = np.arange(7.0)
    for names in (PANDA, ["x", "y"], ["a_long_joint_name_" * 3]):
        n = len(names)
        v = x[:n]
        ref = wire.ReferenceWire(names, 0.001).serialize(v, v, v, 123_456_789_012)
        cmd = wire.CommandWire(names).serialize(v)
        r = store.deserialize_cdr(ref, "trajectory_msgs/msg/JointTrajectory")
        c = store.deserialize_cdr(cmd, "std_msgs/msg/Float64MultiArray")
        assert list(r.points[0].velocities) == list(v) and r.header.stamp.sec == 123
        assert list(c.data) == list(v) and c.layout.dim[0].label == ",".join(names)
        assert len(store.serialize_cdr(r, "trajectory_msgs/msg/JointTrajectory")) == len(ref)


# ------------------------------------------------------------------ JointStateReader

from sensor_msgs.msg import JointState  # noqa: E402

from hipbi_ros.core.exceptions import HipbiError  # noqa: E402

any_float = st.floats(width=64)  # NaN and inf included
JOINT_POOL = PANDA + ["finger_1", "finger_2", "x"]


@st.composite
def joint_states(draw):
    names = draw(st.one_of(
        st.permutations(PANDA),
        st.lists(st.sampled_from(JOINT_POOL), max_size=10),
        st.permutations(JOINT_POOL)))
    n = len(names)

    def values():
        size = draw(st.sampled_from([n, n, n, max(0, n - 1), n + 1, 0]))
        return draw(st.lists(any_float, min_size=size, max_size=size))

    msg = JointState()
    msg.header.stamp.sec = draw(st.integers(-2**31, 2**31 - 1))
    msg.header.stamp.nanosec = draw(st.integers(0, 2**32 - 1))
    msg.header.frame_id = draw(st.text(max_size=12))
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = values(), values(), values()
    return msg


def outcome(fn):
    try:
        s = fn()
    except HipbiError as e:
        return type(e), str(e)
    return s.q.tobytes(), s.qd.tobytes(), s.stamp_ns, s.q.dtype, s.q.flags.writeable


@settings(max_examples=400, deadline=None)
@given(msgs=st.lists(joint_states(), min_size=1, max_size=4))
def test_joint_state_reader_reads_what_the_message_path_reads(msgs):
    """Same sample, or the same error and message, as rclpy's message and
    joint_state_from_msg; each message read twice (the second from the names cache)."""
    reader = wire.JointStateReader(PANDA)
    for msg in msgs:
        want = outcome(lambda: conv.joint_state_from_msg(msg, PANDA))
        blob = serialize_message(msg)
        assert outcome(lambda: reader.read(blob)) == want
        assert outcome(lambda: reader.read(blob)) == want


def test_joint_state_reader_parses_a_names_section_once(monkeypatch):
    """A stream with the same names is parsed by rclpy once, whatever the frame ids (the
    names section is keyed from its aligned start), and every sample equals the message
    path's; new names are parsed again."""
    calls = []
    real = wire.deserialize_message
    monkeypatch.setattr(wire, "deserialize_message", lambda *a: calls.append(1) or real(*a))
    reader = wire.JointStateReader(PANDA)
    rng = np.random.default_rng(2)
    for i in range(40):
        msg = conv.joint_state_msg(PANDA, rng.normal(size=7), rng.normal(size=7), 10 + i,
                                   frame=["", "base", "panda_link0", "w"][i % 4])
        want = outcome(lambda: conv.joint_state_from_msg(msg, PANDA))
        assert outcome(lambda: reader.read(serialize_message(msg))) == want
    assert len(calls) == 1
    other = PANDA[::-1] + ["finger_1"]
    msg = conv.joint_state_msg(other, np.arange(8.0), np.zeros(8), 99)
    assert reader.read(serialize_message(msg)).q.tolist() == list(range(6, -1, -1))
    assert len(calls) == 2


def test_joint_state_reader_falls_back_on_what_it_does_not_parse():
    """A truncated or foreign buffer goes to rclpy's deserializer (whose error it raises)."""
    msg = conv.joint_state_msg(PANDA, np.arange(7.0), np.zeros(7), 5)
    blob = serialize_message(msg)
    reader = wire.JointStateReader(PANDA)
    assert reader.read(blob).q.tolist() == list(range(7))
    with pytest.raises(Exception):
        reader.read(blob[:40])
    with pytest.raises(Exception):
        reader.read(b"\x00\x00" + blob[2:])  # big-endian header on little-endian bytes


def test_joint_state_reader_sample_is_independent_of_the_buffer():
    blob = bytearray(serialize_message(conv.joint_state_msg(PANDA, np.ones(7), np.ones(7), 1)))
    reader = wire.JointStateReader(PANDA)
    reader.read(bytes(blob))
    s = reader.read(bytes(blob))  # cached path
    s.q[0] = 5.0
    assert reader.read(bytes(blob)).q[0] == 1.0
