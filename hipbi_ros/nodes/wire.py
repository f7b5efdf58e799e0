"""Wire formats of the fast topics: the controller's two per-tick messages as serialized
templates rewritten in place, and joint states read from their bytes
(:class:`JointStateReader`).

Building a ``Float64MultiArray`` and a ``JointTrajectory`` as Python objects and letting rclpy
convert them costs about 20 and 55 us per tick (hipbi_ros's own measurement, one process);
at 1 kHz that is a tenth of the period. Only a few fixed-size fields change from tick to tick
(the stamp and the joint values); the joint names, the layout and the point's duration do
not. So each message is serialized once by rclpy itself, with sentinel values in the fields
that change; the sentinels' bytes locate those fields in the CDR buffer, and every tick writes
the new values there and publishes the bytes (``Publisher.publish`` takes a serialized
message as ``bytes``). A subscriber reads from them the message rclpy would have sent (tested
field by field in ``test/test_wire.py``; the CDR layout and its alignment come from rclpy's
serializer, not from this module). Only the padding bytes between fields can differ: rclpy
leaves them uninitialised, so two serializations of one message need not be equal bytes.

A template whose sentinels cannot be located exactly once (an unexpected encoding) raises
:class:`WireError` when it is built; the controller then publishes message objects as before.
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hipbi_ros.core.exceptions import HipbiError, check_finite
from hipbi_ros.nodes import conversions as conv

#: Sentinel stamp (sec, nanosec): an unlikely 8-byte pattern.
_SENTINEL_SEC, _SENTINEL_NSEC = 1_590_694_452, 876_543_219


class WireError(HipbiError):
    """A serialized template could not be built (its fields were not found in the bytes)."""


def _sentinels(n: int, k: int) -> np.ndarray:
    """``n`` distinct doubles, set ``k``: values no real message field is likely to hold."""
    return 98765.4321 + 1.000123e-3 * (np.arange(n) + 64 * k) + 7.7e-9


def locate(blob: bytes, pattern: bytes, what: str) -> int:
    """Offset of the only occurrence of ``pattern`` in ``blob`` (WireError otherwise)."""
    i = blob.find(pattern)
    if i < 0 or blob.find(pattern, i + 1) >= 0:
        raise WireError(f"{what}: its sentinel occurs {'0' if i < 0 else 'more than 1'} "
                        "times in the serialized message")
    return i


def exact(blob: bytes, msg) -> bytes:
    """``blob`` without trailing bytes past the message's last field.

    rclpy's ``serialize_message`` returns a few more bytes than the message's CDR size (seen:
    372 for a 368-byte JointTrajectory); subscribers ignore them, but strict readers of
    recorded bags (rosbags: "CDR message size mismatch") do not. The message ends where the
    shortest prefix still deserializes to ``msg``: any shorter cuts its last field.
    """
    cls = type(msg)
    size = len(blob)
    for cut in range(1, 9):
        try:
            if deserialize_message(blob[:len(blob) - cut], cls) != msg:
                break
        except Exception:  # noqa: BLE001 - rclpy raises when the buffer ends early
            break
        size = len(blob) - cut
    return blob[:size]


class Template:
    """A serialized message whose fixed-size fields are views into its buffer.

    Args:
        msg: the message with sentinel values in the fields that change.
        doubles: ``{name: sentinel values}`` of float64 fields (contiguous in CDR: one
            sequence or array each).
        stamp: locate a header stamp holding the sentinel stamp (``_SENTINEL_*``).
    """

    def __init__(self, msg, doubles: dict, stamp: bool = False):
        blob = exact(serialize_message(msg), msg)
        if blob[:2] != b"\x00\x01":  # CDR little endian: what the views below assume
            raise WireError(f"{type(msg).__name__}: encapsulation {blob[:2].hex()}, "
                            "expected CDR little endian (0001)")
        self._buf = bytearray(blob)
        self.fields = {}
        for name, values in doubles.items():
            v = np.asarray(values, dtype="<f8")
            off = locate(blob, v.tobytes(), name)
            self.fields[name] = np.frombuffer(self._buf, dtype="<f8", count=v.size, offset=off)
        self._stamp = None
        if stamp:
            pat = np.array([_SENTINEL_SEC], "<i4").tobytes() + \
                np.array([_SENTINEL_NSEC], "<u4").tobytes()
            off = locate(blob, pat, "header.stamp")
            self._stamp = (np.frombuffer(self._buf, dtype="<i4", count=1, offset=off),
                           np.frombuffer(self._buf, dtype="<u4", count=1, offset=off + 4))

    def set_stamp(self, ns: int) -> None:
        """Write a header stamp [ns] as :func:`~hipbi_ros.nodes.conversions.to_stamp` does."""
        sec, nsec = divmod(int(ns), 1_000_000_000)
        self._stamp[0][0] = sec
        self._stamp[1][0] = nsec

    def payload(self) -> bytes:
        """The message as it stands (a copy: the publisher may keep it)."""
        return bytes(self._buf)


class CommandWire:
    """``std_msgs/Float64MultiArray`` commands as the controller publishes them (one
    ``layout.dim`` labelled with the comma-joined joint names, size and stride n)."""

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        n = len(self.names)
        s = _sentinels(n, 0)
        self._t = Template(command_msg(self.names, s), {"data": s})
        self._data = self._t.fields["data"]

    def serialize(self, values) -> bytes:
        self._data[:] = values
        return self._t.payload()


class ReferenceWire:
    """The controller's one-point ``trajectory_msgs/JointTrajectory`` reference
    (:func:`~hipbi_ros.nodes.conversions.reference_msg`) for fixed joint names and ``dt``."""

    def __init__(self, names: Sequence[str], dt: float):
        self.names, self.dt = tuple(names), float(dt)
        n = len(self.names)
        s = [_sentinels(n, k) for k in range(3)]
        msg = conv.reference_msg(self.names, s[0], s[1], s[2], 0, self.dt)
        msg.header.stamp.sec, msg.header.stamp.nanosec = _SENTINEL_SEC, _SENTINEL_NSEC
        self._t = Template(msg, {"q": s[0], "qd": s[1], "a": s[2]}, stamp=True)
        self._q, self._qd, self._a = (self._t.fields[k] for k in ("q", "qd", "a"))

    def serialize(self, q, qd, a, stamp: int) -> bytes:
        self._q[:] = q
        self._qd[:] = qd
        self._a[:] = a
        self._t.set_stamp(stamp)
        return self._t.payload()


def command_msg(names: Sequence[str], values) -> Float64MultiArray:
    """The command as a message object (what :class:`CommandWire` serializes)."""
    cmd = Float64MultiArray()
    n = len(names)
    cmd.layout.dim = [MultiArrayDimension(label=",".join(names), size=n, stride=n)]
    cmd.data = conv.float64_array(values)
    return cmd


# ------------------------------------------------------------------ joint states, read raw

_I32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")


class _Cursor:
    """Reads XCDR1 little-endian fields from a serialized message (alignment relative to
    the body, after the 4-byte encapsulation header); :class:`_Malformed` past the end."""

    __slots__ = ("blob", "pos", "end")

    def __init__(self, blob):
        self.blob, self.pos, self.end = blob, 4, len(blob)

    def u32(self) -> int:
        p = self.pos + (-(self.pos - 4) % 4)
        if p + 4 > self.end:
            raise _Malformed
        self.pos = p + 4
        return _U32.unpack_from(self.blob, p)[0]

    def skip_string(self) -> None:
        self.string()

    def string(self) -> bytes:
        """The next string as its length field and its bytes (with the NUL), without the
        padding before them: the same for the same string, wherever it sits."""
        n = self.u32()
        p = self.pos
        if n == 0 or p + n > self.end or self.blob[p + n - 1] != 0:
            raise _Malformed
        self.pos = p + n
        return self.blob[p - 4:p + n]

    def doubles(self) -> np.ndarray:
        n = self.u32()
        p = self.pos + (-(self.pos - 4) % 8) if n else self.pos
        if p + 8 * n > self.end:
            raise _Malformed
        self.pos = p + 8 * n
        return np.frombuffer(self.blob, dtype="<f8", count=n, offset=p)


class _Malformed(Exception):
    """Not the plain layout this reader handles: rclpy's deserializer decides."""


class JointStateReader:
    """``sensor_msgs/JointState`` from its serialized bytes, as
    :func:`~hipbi_ros.nodes.conversions.joint_state_from_msg` would read the message.

    rclpy's deserializer builds a Python message (about 30 us for a Panda's state) that
    the controller reads five fields of. This reader takes the stamp and the position and
    velocity arrays straight from the CDR buffer, and the joint order from the names,
    parsed once per distinct names section (a robot driver sends the same names every
    time). Anything but a well-formed little-endian buffer goes to rclpy's deserializer
    and the message path, so a bad message gets the same error either way (tested on
    generated messages against rclpy in ``test/test_wire.py``).
    """

    def __init__(self, joint_names: Sequence[str]):
        self.joint_names = tuple(joint_names)
        self._names_key = None
        self._idx = None

    def read(self, blob: bytes) -> conv.JointSample:
        try:
            return self._read(blob)
        except _Malformed:
            return conv.joint_state_from_msg(deserialize_message(blob, JointState),
                                             self.joint_names)

    def _read(self, blob: bytes) -> conv.JointSample:
        if len(blob) < 12 or blob[:2] != b"\x00\x01":
            raise _Malformed
        sec, nsec = _I32.unpack_from(blob, 4)
        c = _Cursor(blob)
        c.pos = 12
        c.skip_string()  # header.frame_id
        count = c.u32()
        # The names as their length fields and bytes, without the padding between them
        # (which senders, rclpy among them, leave uninitialised: a key with the padding
        # missed on the same names, and each such state went through rclpy's deserializer).
        key = b"".join([count.to_bytes(4, "little"), *[c.string() for _ in range(count)]])
        pos = c.doubles()
        vel = c.doubles()
        c.doubles()  # effort: read past, unused (a truncated one is malformed, as in rclpy)
        if key != self._names_key:
            # New names: the message path's checks and errors, on the parsed message.
            msg = deserialize_message(blob, JointState)
            sample = conv.joint_state_from_msg(msg, self.joint_names)
            index = {n: i for i, n in enumerate(msg.name)}
            self._idx = np.array([index[j] for j in self.joint_names], dtype=np.intp)
            self._names_key = key
            return sample
        conv.check_joint_lengths(count, pos.shape[0], vel.shape[0])
        q = check_finite("joint_states.position", pos[self._idx])
        qd = check_finite("joint_states.velocity", vel[self._idx])
        return conv.JointSample(q, qd, int(sec) * 1_000_000_000 + int(nsec))
