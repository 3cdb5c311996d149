"""Shared plumbing of the nodes: start-up, QoS, parameters, messages, diagnostics.

Nothing here computes control math; it turns messages into core calls and back.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
import rclpy.logging
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from ..core.errors import ConfigurationError, DesignError
from ..core.plant import SLFM_STATE_NAMES
from ..core.sampled import NANOSECONDS
from ..core.scenario import Scenario, load_scenario
from .executor import LoopExecutor

TIMING_MODES = ("lockstep", "realtime")
LOCKSTEP, REALTIME = TIMING_MODES


# ---------------------------------------------------------------- time and stamps
def stamp_ns(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NANOSECONDS + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    sec, nanosec = divmod(int(ns), NANOSECONDS)
    return Time(sec=sec, nanosec=nanosec)


def steady_clock() -> Clock:
    """A clock for wall-time timers that must run even when sim time stands still."""
    return Clock(clock_type=ClockType.STEADY_TIME)


# ---------------------------------------------------------------- QoS
def loop_qos(reliable: bool, depth: int = 10, keep_for_late_joiners: bool = False) -> QoSProfile:
    """QoS of the loop topics: reliable in lockstep (no sample may be lost), best effort in
    real time (a late sample is worth less than a fresh one).

    ``keep_for_late_joiners`` (transient local) lets a subscriber whose match completes a few
    samples late, as discovery allows, still receive them; volatile subscribers are unaffected.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if keep_for_late_joiners else DurabilityPolicy.VOLATILE,
    )


#: How far (in samples) a recorder may lag behind the loop without losing a message.
RECORDER_LAG = 10_000


def recorded_qos() -> QoSProfile:
    """QoS of every *publisher* of a topic a recorder must get completely, in both timings:
    reliable, transient local and a deep history, so that neither a recorder whose match
    completes late nor one that falls behind for a while loses a sample. The loop never waits for
    it: a keep-last writer does not block, and the loop's own subscriptions (``loop_qos``, best
    effort in real time) are served as they ask."""
    return loop_qos(True, depth=RECORDER_LAG, keep_for_late_joiners=True)


class RecordedPublisher:
    """A publisher with :func:`recorded_qos` that counts what it sent.

    The counts go to /diagnostics (``published <topic>``) so that a bag can be checked for loss
    against the publishers' own word.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile | None = None) -> None:
        self.publisher = node.create_publisher(msg_type, topic, qos or recorded_qos())
        self.topic = topic
        self.count = 0

    def publish(self, msg: Any) -> None:
        self.publisher.publish(msg)
        self.count += 1

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()


def published_counts(*publishers: RecordedPublisher) -> dict[str, int]:
    """Diagnostic values ``published <topic>`` of the given publishers."""
    return {f"published {p.topic}": p.count for p in publishers}


DIAGNOSTICS_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: /clock subscriptions; the simulator publishes with :data:`CLOCK_PUBLISHER_QOS` (deep, for recorders).
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_PUBLISHER_QOS = QoSProfile(depth=RECORDER_LAG, reliability=ReliabilityPolicy.RELIABLE)


# ---------------------------------------------------------------- messages
def joint_state(
    ns: int,
    names: Sequence[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> JointState:
    """A JointState stamped ``ns``; the project's stamped named-vector message."""
    msg = JointState()
    msg.header.stamp = ns_stamp(ns)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def read_joint_state(
    msg: JointState, names: Sequence[str], field: str, require_finite: bool = True
) -> np.ndarray:
    """Values of ``field`` for ``names`` in order; raises ValueError saying what is wrong.

    Rejects unknown or missing joint names, arrays whose length differs from ``name`` and
    (with ``require_finite``) non-finite values, so that nothing malformed reaches the core.
    The hardware bridge passes non-finite values on to the safety layer, which judges them.
    """
    values = getattr(msg, field)
    if len(values) != len(msg.name):
        raise ValueError(f"{field} has {len(values)} entries for {len(msg.name)} names")
    index = {name: i for i, name in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ValueError(f"unknown joint names {list(msg.name)} (expected {list(names)})")
    out = np.array([values[index[n]] for n in names], dtype=float)
    if require_finite and not np.all(np.isfinite(out)):
        raise ValueError(f"non-finite {field} {out.tolist()}")
    return out


# ---------------------------------------------------------------- parameters
def float_descriptor(
    description: str, low: float, high: float, read_only: bool = False
) -> ParameterDescriptor:
    """A double parameter with a range. Dynamic typing lets `-p k:=5` (an integer) through;
    :func:`get_float` converts and checks it."""
    return ParameterDescriptor(
        description=description,
        type=ParameterType.PARAMETER_DOUBLE,
        dynamic_typing=True,
        read_only=read_only,
        floating_point_range=[FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)],
    )


def check_float(name: str, value: Any, low: float, high: float) -> float:
    """``value`` as a float in [low, high], or ConfigurationError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigurationError(f"parameter {name}: expected a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out) or not low <= out <= high:
        raise ConfigurationError(f"parameter {name}: {out} outside [{low}, {high}]")
    return out


def declare_float(
    node: Node, name: str, default: float, low: float, high: float, description: str, read_only: bool = False
) -> float:
    """Declare a ranged double parameter and return its checked value."""
    node.declare_parameter(name, float(default), float_descriptor(description, low, high, read_only))
    return check_float(name, node.get_parameter(name).value, low, high)


def declare_string(
    node: Node,
    name: str,
    default: str,
    description: str,
    choices: Sequence[str] | None = None,
    read_only: bool = True,
) -> str:
    """Declare a string parameter, optionally one of ``choices``."""
    extra = f"one of {', '.join(choices)}" if choices else ""
    node.declare_parameter(
        name,
        default,
        ParameterDescriptor(
            description=description,
            type=ParameterType.PARAMETER_STRING,
            read_only=read_only,
            additional_constraints=extra,
        ),
    )
    value = node.get_parameter(name).value
    if not isinstance(value, str) or (choices and value not in choices):
        raise ConfigurationError(f"parameter {name}: {value!r} is not {extra or 'a string'}")
    return value


def declare_bool(node: Node, name: str, default: bool, description: str) -> bool:
    node.declare_parameter(
        name,
        default,
        ParameterDescriptor(description=description, type=ParameterType.PARAMETER_BOOL, read_only=True),
    )
    value = node.get_parameter(name).value
    if not isinstance(value, bool):
        raise ConfigurationError(f"parameter {name}: expected true or false, got {value!r}")
    return value


def declare_output_joint(node: Node, plant_state_names: tuple[str, ...], description: str) -> str:
    """The ``output_joint`` parameter: the joint that carries y (and r); ``servo`` (theta) for
    the SLFM, ``y`` for the numerical examples."""
    default = "servo" if plant_state_names == SLFM_STATE_NAMES else "y"
    return declare_string(node, "output_joint", default, description)


def declare_loop_parameters(node: Node) -> tuple[Scenario, str, str, float]:
    """The parameters every loop node shares (the ``/**`` section of config/ros/*.yaml).

    Returns (scenario, controller key, timing mode, sample period in s). The sample rate
    defaults to the scenario's step, so the scenario file stays the one source of truth.

    In lockstep every stamp is sim time, set by the simulator's /clock; the observer and the
    controller work on the stamps of their inputs and need no clock subscription of their own
    (``use_sim_time`` may still be set; it costs one /clock delivery per sample and node).
    """
    name = declare_string(node, "scenario", "slfm", "core scenario name (config/scenarios) or YAML path")
    key = declare_string(node, "controller", "proposed", "controller key in the scenario")
    timing = declare_string(node, "timing", LOCKSTEP, "lockstep (sim time) or realtime", TIMING_MODES)
    scenario = load_scenario(name)
    scenario.controller_spec(key)
    rate = declare_float(
        node, "rate_hz", 1.0 / scenario.step, 1.0, 20000.0, "sample rate [Hz]", read_only=True
    )
    return scenario, key, timing, 1.0 / rate


# ---------------------------------------------------------------- diagnostics and logging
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


class RollingStats:
    """Recent samples of a quantity (e.g. latency) for p50/p99 on /diagnostics."""

    def __init__(self, size: int = 5000) -> None:
        self.values: deque[float] = deque(maxlen=size)

    def add(self, value: float) -> None:
        self.values.append(value)

    def percentile(self, q: float) -> float:
        return float(np.percentile(self.values, q)) if self.values else float("nan")


class SampleStats:
    """Samples a node handled, their rate since the last report and the compute time each took."""

    def __init__(self) -> None:
        self.count = 0
        self.compute = RollingStats(5000)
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


def diagnostic_stamp(node: Node, timing: str, last_sample_ns: int | None) -> Time:
    """Stamp for /diagnostics: the latest sample's (sim) time in lockstep, else the node clock."""
    if timing == LOCKSTEP and last_sample_ns is not None:
        return ns_stamp(last_sample_ns)
    return node.get_clock().now().to_msg()


def diagnostic_array(
    stamp: Time, name: str, level: int, message: str, values: dict[str, Any], hardware_id: str = ""
) -> DiagnosticArray:
    """One DiagnosticStatus in a DiagnosticArray."""
    status = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]


# ---------------------------------------------------------------- main
def run_node(
    factory: Callable[[], Node], args: list[str] | None = None, finish_on_signal: bool = False
) -> int:
    """Start one node, spin it until SIGINT/SIGTERM, shut down without a traceback.

    A configuration or design error, or a parameter value rclpy refuses, stops the node with one
    line naming the culprit and exit status 2 (no output was ever sent, so the actuator stays at
    its safe 0 V). After a clean shutdown the process exits at once (``os._exit``): interpreter
    and DDS teardown otherwise take up to a second more, and a node must stop within 2 s.

    ``finish_on_signal``: SIGINT/SIGTERM do not shut the context down at once; the spin stops and
    the node's ``finish(executor)`` runs with the context still up (the recorder takes what its
    subscriptions still hold before it closes the bag).
    """
    argv = args if args is not None else sys.argv
    user_args = argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in user_args or "--help" in user_args:
        module = sys.modules.get(getattr(factory, "__module__", ""))
        name = Path(argv[0]).stem if argv else "node"  # the executable, or the module file
        print(f"usage: ros2 run egeso_smc_ros {name} [--ros-args --params-file FILE -p NAME:=VALUE ...]\n")
        print((module.__doc__ or "").strip() if module else "")
        return 0
    # rcl logs its own line for a bad params file; ours below names the file once.
    rclpy.logging.set_logger_level("rcl", rclpy.logging.LoggingSeverity.FATAL)
    stop_requested: list[int] = []
    try:
        if finish_on_signal:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda signum, _frame: stop_requested.append(signum))
        else:
            rclpy.init(args=argv)
    except RCLError as exc:
        print(f"[egeso_smc_ros] cannot start: {str(exc).splitlines()[0]}", file=sys.stderr)
        return _exit(2)
    rclpy.logging.set_logger_level("rcl", rclpy.logging.LoggingSeverity.UNSET)
    node: Node | None = None
    code = 0
    # From the moment the context shuts down (a signal, or our own teardown), the process has
    # TEARDOWN_BUDGET s left: DDS teardown was seen to hang now and then on these machines
    # (FastDDS, peers starting or stopping at the same time), and a node must stop within 2 s.
    exit_code = [0]
    _exit_after_shutdown(rclpy.get_default_context(), TEARDOWN_BUDGET, exit_code)
    try:
        node = factory()
        executor = LoopExecutor(node)
        if finish_on_signal:
            while not stop_requested and node.context.ok():
                executor.spin_once()
            node.finish(executor)  # type: ignore[attr-defined]
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigurationError, DesignError) as exc:
        print(f"[egeso_smc_ros] {exc}", file=sys.stderr)
        code = 2
    except ParameterException as exc:
        print(f"[egeso_smc_ros] parameter {str(exc).splitlines()[0]}", file=sys.stderr)
        code = 2
    finally:
        exit_code[0] = code
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()  # before teardown: the recorder's bag is complete whatever follows
            node.destroy_node()
        rclpy.try_shutdown()
    return _exit(code)


#: Seconds a node may spend in teardown after its context shut down before it exits anyway.
TEARDOWN_BUDGET = 1.5


def _exit_after_shutdown(context: Any, seconds: float, code: list[int]) -> None:
    """Exit with ``code[0]`` (read then) ``seconds`` after ``context`` stops being ok, from a
    daemon thread that polls it. (With an on_shutdown callback instead, a node was once still
    running 10 s after SIGTERM in a full test run; polling does not depend on that callback.)"""

    def watch() -> None:
        while context.ok():
            time.sleep(0.05)
        time.sleep(seconds)
        _exit(code[0])

    threading.Thread(target=watch, name="teardown_watchdog", daemon=True).start()


def _exit(code: int) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
