"""/diagnostics of the nodes (diagnostic_msgs), rolling statistics and throttled warnings."""

from __future__ import annotations

import itertools
import math
import struct
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node

from .messages import CDR_LE, cdr_pad, steady_clock
from .parameters import LOCKSTEP
from .qos import DIAGNOSTICS_QOS

OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]
#: [s] each node's periodic report starts this long after the previous one's in its process (not
#: a divisor of the period: the reports of several nodes never fall due together).
REPORT_PHASE_STEP = 0.137
_reports = itertools.count()


def create_report_timer(node: Node, callback: Callable[[], None], period: float = 1.0) -> None:
    """Call ``callback`` every ``period`` seconds on the steady clock, its phase spread from the
    other reports of this process: nodes composed in one process otherwise all report in the same
    millisecond, a burst of 4-6 ms a second that cost a 1 kHz loop several periods."""
    clock = steady_clock()
    delay = (next(_reports) * REPORT_PHASE_STEP) % period
    if delay == 0.0:
        node.create_timer(period, callback, clock=clock)
        return

    def start() -> None:
        first.cancel()
        node.create_timer(period, callback, clock=clock)
        callback()

    first = node.create_timer(delay, start, clock=clock)


class ThrottledLog:
    """Log a warning at most once per ``period`` seconds per key, counting the suppressed."""

    def __init__(self, node: Node, period: float = 2.0) -> None:
        self.node, self.period = node, period
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def warn(self, key: str, message: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period:
            self._last[key] = now
            n = self.counts[key]
            self.node.get_logger().warning(f"{message} ({n} so far)" if n > 1 else message)


class LatencyHistogram:
    """Durations of a whole run in log-spaced bins, for p50/p99/max on /diagnostics.

    Adding is O(1). A percentile walks blocks of :attr:`BLOCK` bins, then the bins of one block:
    walking all 2084 bins cost about 100 us a percentile, reports on a 1 kHz loop's thread that
    made it miss periods. A percentile is the upper edge of its bin: at most ``resolution``
    (relative) above the true value, never below it.
    """

    _BLOCK_SHIFT = 6
    #: Bins a block (a power of two: a bin's block is its index shifted).
    BLOCK = 1 << _BLOCK_SHIFT

    def __init__(self, low: float = 1e-7, high: float = 100.0, resolution: float = 0.01) -> None:
        self.low = low
        self._log_step = math.log1p(resolution)
        self.bins = [0] * (int(math.log(high / low) / self._log_step) + 2)
        self.blocks = [0] * ((len(self.bins) >> self._BLOCK_SHIFT) + 1)  # the sum of each block's bins
        self.count = 0
        self._max = -math.inf

    def add(self, value: float) -> None:
        if not value > self.low:  # also nan: counted in the lowest bin
            index = 0
        else:
            index = min(int(math.log(value / self.low) / self._log_step) + 1, len(self.bins) - 1)
        self.bins[index] += 1
        self.blocks[index >> self._BLOCK_SHIFT] += 1
        self.count += 1
        self._max = max(self._max, value)

    def percentile(self, q: float) -> float:
        if not self.count:
            return float("nan")
        # The first bin, not empty, with at least the rank at or below it lies in the first
        # block, not empty, with the rank at or below its end.
        rank, seen, block = q / 100.0 * self.count, 0, 0
        for n in self.blocks:
            if n and seen + n >= rank:
                break
            seen += n
            block += 1
        else:
            return self._max
        first = block << self._BLOCK_SHIFT
        for index in range(first, min(first + self.BLOCK, len(self.bins))):
            n = self.bins[index]
            seen += n
            if seen >= rank and n:
                edge = self.low * math.exp(index * self._log_step)
                return min(edge, self._max)
        return self._max

    def max(self) -> float:
        return self._max if self.count else float("nan")


class SampleStats:
    """Samples a node handled, their rate since the last report and the compute time each took."""

    def __init__(self) -> None:
        self.count = 0
        self.compute = LatencyHistogram()
        self._mark = (time.monotonic(), 0)

    def add(self, compute_s: float) -> None:
        self.count += 1
        self.compute.add(compute_s)

    def report(self) -> dict[str, float]:
        """samples, rate_hz (since the previous report), compute_p50_s, compute_p99_s."""
        now = time.monotonic()
        rate = (self.count - self._mark[1]) / max(now - self._mark[0], 1e-9)
        self._mark = (now, self.count)
        return {
            "samples": self.count,
            "rate_hz": rate,
            "compute_p50_s": self.compute.percentile(50),
            "compute_p99_s": self.compute.percentile(99),
        }


_UINT32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec


def encode_diagnostic_array(
    ns: int, name: str, level: int, message: str, values: dict[str, Any], hardware_id: str = ""
) -> bytes:
    """A DiagnosticArray of one DiagnosticStatus (``values`` as its KeyValues) stamped ``ns``,
    serialized (CDR, little endian) without building its messages: the objects and their
    serialization cost ~100 us a report here, on the loop's thread."""
    out = bytearray(CDR_LE)
    out += _STAMP.pack(*divmod(ns, 1_000_000_000))
    _cdr_string(out, "")  # header.frame_id
    _cdr_align(out)
    out += _UINT32.pack(1)  # one status
    out.append(level)
    for text in (name, message, hardware_id):
        _cdr_string(out, text)
    _cdr_align(out)
    out += _UINT32.pack(len(values))
    for key, value in values.items():
        _cdr_string(out, key)
        _cdr_string(out, _fmt(value))
    return bytes(out)


def _cdr_align(out: bytearray) -> None:
    """Pad to 4 bytes, counted from after the encapsulation header."""
    out += bytes(cdr_pad(len(out) - len(CDR_LE), 4))


def _cdr_string(out: bytearray, text: str) -> None:
    """A ROS string: up to its first NUL, as rclpy serializes it (a C string)."""
    data = text.encode().split(b"\x00", 1)[0]
    _cdr_align(out)
    out += _UINT32.pack(len(data) + 1)
    out += data
    out.append(0)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


class Diagnostics:
    """A node's /diagnostics publisher: one status named ``egeso_smc_ros: <role>``, or
    ``egeso_smc_ros: <namespace>/<role>`` for a node in a namespace (two arms side by side
    report under names of their own).

    Stamped with the latest sample's (sim) time in lockstep (0 before the first sample: sim time
    starts there), else the node clock, so that a lockstep bag's diagnostics line up with its
    samples.
    """

    def __init__(self, node: Node, role: str, timing: str = "", hardware_id: str = "") -> None:
        self.node = node
        namespace = node.get_namespace().strip("/")
        self.name = f"egeso_smc_ros: {namespace + '/' if namespace else ''}{role}"
        self.timing = timing
        self.hardware_id = hardware_id
        self.publisher = node.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)

    def publish(self, level: int, message: str, values: dict[str, Any], sample_ns: int | None = None) -> None:
        ns = (sample_ns or 0) if self.timing == LOCKSTEP else self.node.get_clock().now().nanoseconds
        self.publisher.publish(
            encode_diagnostic_array(ns, self.name, level, message, values, self.hardware_id)
        )
