"""The nodes' own JointState and Clock serialisation against rclpy's (no DDS needed).

Truth: ``rclpy.serialization`` (the middleware's type support, an independent implementation
of the same CDR encoding). Whatever our encoder writes, rclpy must read back as the same
message; whatever rclpy writes, our decoder must read as the same values, including through
its cached layout and after the layout changes between messages.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from egeso_smc_ros.nodes.diagnostics import LatencyHistogram
from egeso_smc_ros.nodes.messages import (
    JointReader,
    JointStateDecoder,
    JointStateMessage,
    decode_clock,
    decode_joint_state,
    encode_clock,
    joint_state,
)

NS_MAX = 2**31 * 1_000_000_000 - 1  # the largest stamp an int32 second can hold
names = st.lists(
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12), max_size=6
)
values = st.lists(st.floats(allow_nan=False, width=64), max_size=6)
stamps = st.integers(min_value=0, max_value=NS_MAX)


def rclpy_message(
    ns: int, name: list[str], p: list[float], v: list[float], e: list[float], frame: str = ""
) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    msg.header.frame_id = frame
    msg.name, msg.position, msg.velocity, msg.effort = name, p, v, e
    return msg


@settings(max_examples=300, deadline=None)
@given(stamps, names, values, values, values)
def test_encoded_joint_state_reads_back_in_rclpy(
    ns: int, name: list[str], p: list[float], v: list[float], e: list[float]
) -> None:
    msg = deserialize_message(JointStateMessage(name).encode(ns, p, v, e), JointState)
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == ns
    assert msg.header.frame_id == ""
    assert list(msg.name) == name
    assert (list(msg.position), list(msg.velocity), list(msg.effort)) == (p, v, e)


@settings(max_examples=300, deadline=None)
@given(stamps, names, values, values, values, st.sampled_from(["", "b", "base_link"]))
def test_rclpy_joint_state_decodes(
    ns: int, name: list[str], p: list[float], v: list[float], e: list[float], frame: str
) -> None:
    data = serialize_message(rclpy_message(ns, name, p, v, e, frame))
    decoder = JointStateDecoder()
    for sample in (decode_joint_state(data), decoder.decode(data), decoder.decode(data)):  # 2nd: cached
        assert sample.stamp_ns == ns
        assert sample.name == name
        assert (list(sample.position), list(sample.velocity), list(sample.effort)) == (p, v, e)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(stamps, names, values, values, values), min_size=2, max_size=8))
def test_cached_decoder_follows_layout_changes(messages: list[tuple]) -> None:
    """One decoder, messages of changing names and lengths (also of equal total size): every
    one decodes as rclpy wrote it."""
    decoder = JointStateDecoder()
    for ns, name, p, v, e in messages:
        sample = decoder.decode(serialize_message(rclpy_message(ns, name, p, v, e)))
        assert (sample.stamp_ns, sample.name) == (ns, name)
        assert (list(sample.position), list(sample.velocity), list(sample.effort)) == (p, v, e)


def test_same_size_other_counts_is_not_taken_for_the_cached_layout() -> None:
    """[a b] + [c] and [a] + [b c]: the same length, the same names; different arrays."""
    decoder = JointStateDecoder()
    enc = JointStateMessage(["x"])
    first = decoder.decode(enc.encode(1, (1.0, 2.0), (3.0,)))
    second = decoder.decode(enc.encode(2, (4.0,), (5.0, 6.0)))
    assert (first.position, first.velocity) == ((1.0, 2.0), (3.0,))
    assert (second.position, second.velocity) == ((4.0,), (5.0, 6.0))


def test_non_finite_values_survive_the_round_trip() -> None:
    data = JointStateMessage(["a", "b", "c"]).encode(5, (math.nan, math.inf, -math.inf))
    sample = decode_joint_state(data)
    assert math.isnan(sample.position[0]) and sample.position[1:] == (math.inf, -math.inf)


@pytest.mark.parametrize("cut", [0, 3, 10, 20, 30])
def test_truncated_bytes_raise_value_error(cut: int) -> None:
    data = JointStateMessage(["servo", "tip"]).encode(7, (1.0, 2.0), effort=(0.5,))
    with pytest.raises(ValueError, match="malformed JointState"):
        decode_joint_state(data[:cut] if cut > 3 else data[:4] + b"\x05")


def test_big_endian_goes_through_rclpy() -> None:
    """A big-endian CDR header (0x0000) is not the fast path; rclpy's deserialiser decides."""
    data = bytearray(JointStateMessage(["servo"]).encode(7, (1.0,)))
    data[1] = 0x00
    with pytest.raises(ValueError, match="malformed JointState"):
        decode_joint_state(bytes(data[:12]))


def test_message_object_path_equals_the_bytes_path() -> None:
    built = joint_state(123_456_789_012, ("servo",), (0.25,), effort=(-1.5,))
    sample = decode_joint_state(serialize_message(built))
    assert (sample.stamp_ns, sample.name, sample.position, sample.effort) == (
        123_456_789_012,
        ["servo"],
        (0.25,),
        (-1.5,),
    )


@given(stamps)
def test_clock_round_trips_through_rclpy(ns: int) -> None:
    assert decode_clock(serialize_message(_clock(ns))) == ns
    back = deserialize_message(encode_clock(ns), Clock).clock
    assert back.sec * 1_000_000_000 + back.nanosec == ns


def _clock(ns: int) -> Clock:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
    return msg


def test_clock_rejects_short_bytes() -> None:
    with pytest.raises(ValueError):
        decode_clock(b"\x00\x01\x00\x00" + struct.pack("<i", 3))


# ---------------------------------------------------------------- reading by name
def test_reader_orders_by_name_and_rejects_what_is_wrong() -> None:
    reader = JointReader(("tip", "servo"))
    sample = decode_joint_state(JointStateMessage(["servo", "tip"]).encode(0, (1.0, 2.0)))
    assert reader.read(sample, "position") == [2.0, 1.0]
    with pytest.raises(ValueError, match="unknown joint names"):
        reader.read(decode_joint_state(JointStateMessage(["servo"]).encode(0, (1.0,))), "position")
    with pytest.raises(ValueError, match="effort has 0 entries for 2 names"):
        reader.read(sample, "effort")
    nan = decode_joint_state(JointStateMessage(["servo", "tip"]).encode(0, (math.nan, 2.0)))
    with pytest.raises(ValueError, match="non-finite position"):
        reader.read(nan, "position")
    assert math.isnan(reader.read(nan, "position", require_finite=False)[1])


# ---------------------------------------------------------------- latency percentiles
@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(min_value=1e-6, max_value=10.0), min_size=1, max_size=400),
    st.sampled_from([50, 90, 99, 100]),
)
def test_histogram_percentile_is_within_its_resolution_above_the_true_one(
    samples: list[float], q: int
) -> None:
    """The reported percentile lies in [true, true * (1 + resolution)] for the nearest-rank
    percentile (the smallest sample with at least q % of the samples at or below it)."""
    hist = LatencyHistogram(resolution=0.01)
    for s in samples:
        hist.add(s)
    ordered = sorted(samples)
    true = ordered[max(0, math.ceil(q / 100 * len(ordered)) - 1)]
    got = hist.percentile(q)
    assert true * (1 - 1e-12) <= got <= true * 1.01 * (1 + 1e-12)
    assert hist.max() == max(samples)


def walk_every_bin(hist: LatencyHistogram, q: float) -> float:
    """The percentile by walking every bin in turn (the second method)."""
    rank, seen = q / 100.0 * hist.count, 0
    for index, n in enumerate(hist.bins):
        seen += n
        if seen >= rank and n:
            return min(hist.low * math.exp(index * hist._log_step), hist.max())
    return hist.max()


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(1e-9, 1e3, allow_nan=False), min_size=1, max_size=300),
    st.sampled_from([0, 1, 50, 99, 99.9, 100]),
)
def test_histogram_block_walk_finds_the_bin_a_walk_of_every_bin_finds(samples: list[float], q: float) -> None:
    """Samples below the lowest bin, above the highest, on block edges: the same bin either way,
    and the block sums stay the sums of their bins."""
    hist = LatencyHistogram()
    for s in samples:
        hist.add(s)
    assert hist.percentile(q) == walk_every_bin(hist, q)
    blocks = [sum(hist.bins[i : i + hist.BLOCK]) for i in range(0, len(hist.bins), hist.BLOCK)]
    assert hist.blocks[: len(blocks)] == blocks and sum(hist.blocks) == hist.count


def test_histogram_of_nothing_is_nan_and_of_a_spread_matches_numpy() -> None:
    hist = LatencyHistogram()
    assert math.isnan(hist.percentile(50)) and math.isnan(hist.max())
    x = np.random.default_rng(3).lognormal(-7.0, 1.0, 20_000)
    for v in x:
        hist.add(float(v))
    for q in (50, 99):
        assert hist.percentile(q) == pytest.approx(np.percentile(x, q), rel=0.02)


@settings(max_examples=150, deadline=None)
@given(
    st.integers(0, 2**62),
    st.text(max_size=9),
    st.sampled_from([0, 1, 2, 3]),
    st.text(max_size=7),
    st.dictionaries(
        st.text(max_size=6),
        st.one_of(
            st.floats(allow_nan=True), st.integers(-(10**6), 10**6), st.text(max_size=5), st.booleans()
        ),
        max_size=6,
    ),
    st.text(max_size=3),
)
def test_diagnostic_array_bytes_equal_rclpys_serialization_of_the_messages(
    ns: int, name: str, level: int, message: str, values: dict[str, object], hardware_id: str
) -> None:
    """Strings of every length (each alignment), unicode, no values and several: the bytes are
    what rclpy serializes for the same messages built field by field."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import deserialize_message, serialize_message

    from egeso_smc_ros.nodes.diagnostics import _fmt, encode_diagnostic_array

    status = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp.sec, array.header.stamp.nanosec = divmod(ns % 2**31 * 10**9 + ns % 10**9, 10**9)
    stamp_ns = array.header.stamp.sec * 10**9 + array.header.stamp.nanosec
    got = encode_diagnostic_array(stamp_ns, name, level, message, values, hardware_id)
    # rclpy leaves its padding bytes as they were in memory: the layout is compared through
    # the length and rclpy's own reading of the bytes.
    theirs = serialize_message(array)
    assert len(got) == len(theirs)
    # What a subscriber reads (a string ends at its first NUL, as in C).
    assert deserialize_message(got, DiagnosticArray) == deserialize_message(theirs, DiagnosticArray)
