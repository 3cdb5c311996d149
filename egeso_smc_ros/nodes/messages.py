"""Stamps and the project's stamped named-vector message, sensor_msgs/JointState.

Every loop topic is a JointState: ``header.stamp`` is the sample it belongs to, ``name`` the
joints (or estimated quantities), and ``position``/``velocity``/``effort`` the values in SI
units (REP-103: rad, rad/s, V).

The loop nodes put JointStates on the wire as serialized CDR themselves (:class:`JointStateMessage`
encodes, :func:`decode_joint_state` decodes raw subscriptions' bytes): measured here, rclpy's
conversion between a Python message object and its C form costs about three times the delivery
itself (bench/bench_ros_loop.py prints both round trips side by side). What goes on the wire is
the standard message, byte for byte what rclpy would send (tested against rclpy's own
serialisation), so every other ROS tool and node reads it as usual. Bytes in an encoding the
fast path does not know (anything but little-endian plain CDR) go through rclpy's deserialiser.
"""

from __future__ import annotations

import math
import struct
from array import array
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ..core.sampled import NANOSECONDS


def stamp_ns(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * NANOSECONDS + stamp.nanosec


def ns_stamp(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    sec, nanosec = divmod(int(ns), NANOSECONDS)
    return Time(sec=sec, nanosec=nanosec)


def steady_clock() -> Clock:
    """A clock for wall-time timers that must run even when sim time stands still."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def joint_state(
    ns: int,
    names: Sequence[str],
    position: Iterable[float] = (),
    velocity: Iterable[float] = (),
    effort: Iterable[float] = (),
) -> JointState:
    """A new JointState stamped ``ns``."""
    return JointStateMessage(names).fill(ns, position, velocity, effort)


#: Encapsulation header of little-endian plain CDR (XCDR1), what ROS 2 middlewares send.
CDR_LE = b"\x00\x01\x00\x00"


class JointSample(NamedTuple):
    """A decoded JointState: what the loop nodes read of it."""

    stamp_ns: int
    name: list[str]
    position: Sequence[float]
    velocity: Sequence[float]
    effort: Sequence[float]


def cdr_pad(offset: int, alignment: int) -> int:
    """Padding bytes before a value of ``alignment`` at ``offset`` (counted, as CDR aligns, from
    the end of the 4-byte encapsulation header)."""
    return -offset % alignment


class JointStateMessage:
    """JointStates with fixed names, serialized as CDR: :meth:`encode` gives the bytes a
    publisher sends as they are (``publisher.publish(bytes)``); :meth:`fill` gives a message
    object for code that wants one."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)
        self.msg = JointState()
        self.msg.name = list(names)
        self._stamp = self.msg.header.stamp
        # Offsets count from the end of the 4-byte encapsulation header, as CDR aligns them.
        body = bytearray(b"\x01\x00\x00\x00\x00")  # frame_id: "" (length 1, the NUL)
        body += bytes(cdr_pad(8 + len(body), 4)) + struct.pack("<I", len(self.names))
        for name in self.names:
            raw = name.encode() + b"\x00"
            body += bytes(cdr_pad(8 + len(body), 4)) + struct.pack("<I", len(raw)) + raw
        self._names_blob = bytes(body)
        self._tail_start = 8 + len(body)
        self._tails: dict[tuple[int, int, int], struct.Struct] = {}

    def _tail(self, counts: tuple[int, int, int]) -> struct.Struct:
        """The layout of the three double arrays after the names, for these lengths."""
        layout = self._tails[counts] = struct.Struct(_arrays_format(self._tail_start + 4, counts))
        return layout

    def encode(
        self,
        ns: int,
        position: Sequence[float] = (),
        velocity: Sequence[float] = (),
        effort: Sequence[float] = (),
    ) -> bytes:
        """The serialized JointState (CDR, little endian) stamped ``ns``."""
        counts = (len(position), len(velocity), len(effort))
        layout = self._tails.get(counts) or self._tail(counts)
        sec, nanosec = divmod(ns, NANOSECONDS)
        tail = layout.pack(counts[0], *position, counts[1], *velocity, counts[2], *effort)
        return CDR_LE + struct.pack("<iI", sec, nanosec) + self._names_blob + tail

    def fill(
        self,
        ns: int,
        position: Iterable[float] = (),
        velocity: Iterable[float] = (),
        effort: Iterable[float] = (),
    ) -> JointState:
        """The one message object of this publisher, stamped ``ns`` with these values."""
        self._stamp.sec, self._stamp.nanosec = divmod(ns, NANOSECONDS)
        msg = self.msg
        # array('d', ...) is the message's own storage type: assigned without per-value checks.
        msg.position = array("d", position)
        msg.velocity = array("d", velocity)
        msg.effort = array("d", effort)
        return msg


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def decode_joint_state(data: bytes) -> JointSample:
    """A serialized sensor_msgs/JointState as a :class:`JointSample`; ValueError if malformed."""
    return _parse(data)[0]


class JointStateDecoder:
    """:func:`decode_joint_state` for one subscription: a publisher sends the same names and
    array lengths in every sample, so once a layout is parsed, a message with the same length
    and the same bytes from frame_id to the arrays is unpacked in one call."""

    def __init__(self) -> None:
        self._length = -1
        self._skeleton = b""
        self._names: list[str] = []
        self._values: struct.Struct | None = None
        self._counts = (0, 0, 0)

    def decode(self, data: bytes) -> JointSample:
        if len(data) == self._length and data[12 : 12 + len(self._skeleton)] == self._skeleton:
            assert self._values is not None
            flat = self._values.unpack_from(data, 12 + len(self._skeleton))
            n0, n1, n2 = self._counts
            # The count words sit before each array: the same counts, the same layout.
            if flat[0] == n0 and flat[n0 + 1] == n1 and flat[n0 + n1 + 2] == n2:
                sec, nanosec = _STAMP.unpack_from(data, 4)
                return JointSample(
                    sec * NANOSECONDS + nanosec,
                    self._names,
                    flat[1 : n0 + 1],
                    flat[n0 + 2 : n0 + n1 + 2],
                    flat[n0 + n1 + 3 :],
                )
        sample, values_start, counts = _parse(data)
        if values_start > 0:  # cache the layout (plain little-endian CDR only)
            self._length, self._skeleton = len(data), bytes(data[12:values_start])
            self._names, self._counts = sample.name, counts
            self._values = struct.Struct(_arrays_format(values_start, counts))
        return sample


def _arrays_format(start: int, counts: tuple[int, int, int]) -> str:
    """struct format of the three double arrays, each after its count word; the first count
    word sits at ``start`` (an offset in the message, the 4-byte header included)."""
    fmt, offset = "<", start
    for n in counts:
        pad = -(offset - 4) % 4
        fmt += (f"{pad}x" if pad else "") + "I"
        offset += pad + 4
        if n:
            pad = -(offset - 4) % 8
            fmt += (f"{pad}x" if pad else "") + f"{n}d"
            offset += pad + 8 * n
    return fmt


def _parse(data: bytes) -> tuple[JointSample, int, tuple[int, int, int]]:
    """The sample, where the first array's count word starts (0 for the slow path), the counts."""
    if data[:2] != CDR_LE[:2]:
        return _decode_slow(data), 0, (0, 0, 0)
    try:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        (n,) = _U32.unpack_from(data, 12)
        offset = 16 + n
        offset += -(offset - 4) % 4
        (count,) = _U32.unpack_from(data, offset)
        offset += 4
        names = []
        for _ in range(count):
            offset += -(offset - 4) % 4
            (n,) = _U32.unpack_from(data, offset)
            if n == 0 or data[offset + 3 + n] != 0:
                raise ValueError("a name is not a NUL-terminated string")
            names.append(data[offset + 4 : offset + 3 + n].decode())
            offset += 4 + n
        offset += -(offset - 4) % 4
        start = offset
        arrays, counts = [], []
        for _ in range(3):
            offset += -(offset - 4) % 4
            (count,) = _U32.unpack_from(data, offset)
            offset += 4
            counts.append(count)
            if count:
                offset += -(offset - 4) % 8
                arrays.append(struct.unpack_from(f"<{count}d", data, offset))
                offset += 8 * count
            else:
                arrays.append(())
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"malformed JointState ({exc})") from None
    c0, c1, c2 = counts
    return JointSample(sec * NANOSECONDS + nanosec, names, *arrays), start, (c0, c1, c2)


def _decode_slow(data: bytes) -> JointSample:
    """Any other encapsulation, through rclpy's deserialiser."""
    try:
        msg = deserialize_message(data, JointState)
    except Exception as exc:  # the middleware's own error for bytes it cannot read
        raise ValueError(f"malformed JointState ({exc})") from None
    stamp = msg.header.stamp
    return JointSample(stamp_ns(stamp), list(msg.name), msg.position, msg.velocity, msg.effort)


def decode_clock(data: bytes) -> int:
    """A serialized rosgraph_msgs/Clock (or builtin_interfaces/Time) as integer nanoseconds."""
    if data[:2] != CDR_LE[:2] or len(data) < 12:
        raise ValueError("not a little-endian CDR Clock message")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * NANOSECONDS + nanosec


def encode_clock(ns: int) -> bytes:
    """A serialized rosgraph_msgs/Clock of integer nanoseconds."""
    return CDR_LE + _STAMP.pack(*divmod(ns, NANOSECONDS))


class JointReader:
    """Reads the values of ``names`` from JointStates, in that order.

    Rejects unknown or missing names, value arrays whose length differs from ``name`` and (by
    default) non-finite values, with a ValueError saying what is wrong, so that nothing malformed
    reaches the core. Where each name sits is computed once per name list seen.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self._layout: list[str] | None = None
        self._index: list[int] = []
        self._decoder = JointStateDecoder()

    def decode(self, data: bytes) -> JointSample:
        """A raw subscription's bytes as a JointSample (ValueError if malformed)."""
        return self._decoder.decode(data)

    def read(self, msg: JointState | JointSample, field: str, require_finite: bool = True) -> list[float]:
        names = msg.name
        if names != self._layout:
            index = {name: i for i, name in enumerate(names)}
            if any(n not in index for n in self.names):
                raise ValueError(f"unknown joint names {list(names)} (expected {list(self.names)})")
            self._layout, self._index = list(names), [index[n] for n in self.names]
        values = getattr(msg, field)
        if len(values) != len(names):
            raise ValueError(f"{field} has {len(values)} entries for {len(names)} names")
        out = [values[i] for i in self._index]
        if require_finite and not all(map(math.isfinite, out)):
            raise ValueError(f"non-finite {field} {out}")
        return out

    def read_one(self, msg: JointState | JointSample, field: str, require_finite: bool = True) -> float:
        """The value of the first name (the usual one-joint topic)."""
        return self.read(msg, field, require_finite)[0]
