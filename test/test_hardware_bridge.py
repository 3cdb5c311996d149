"""The hardware bridge against a fake driver (test/fake_driver.py), over real DDS.

Processes run in the module's own DDS domain (``ros_domain``); a probe node in this process
(its own rclpy context, spun by a SingleThreadedExecutor) watches topics and /diagnostics.

Tests
-----
test_closed_loop_through_bridge_equals_core
    Lockstep: observer, controller and reference_generator (config/ros/slfm.yaml, proposed
    controller) with the bridge and the fake driver in the plant simulator's place, the driver
    publishing theta in rad with the opposite sign and alpha as strain-gauge volts (gain, offset,
    sign), the bridge forwarding ``std_msgs/Float64``. Over 1.5 s (1501 samples, before the
    scenario's disturbance pulse at 11 s, which a real plant does not take as an input), theta
    and the commands equal the core's sampled-data simulation exactly (difference 0.0), the
    measured effort is the previous command, and alpha on joint_states (the samples after the
    probe's match, which may be late) equals the core to 1e-12 (the volts round trip is not
    exact in floating point).
test_command_watchdog_fires_and_fresh_command_resumes
test_measurement_faults_latch_and_reset_only_when_clear
test_soft_limit_latches_and_resets_only_when_back_inside
test_estop_wins_over_everything
test_nothing_unsafe_reaches_the_driver (hypothesis)
    Real time, one bridge (500 Hz, Float64MultiArray, command and measurement timeout 50 ms)
    and one fake driver (500 Hz, theta in encoder counts) shared by the tests; the probe plays
    the controller (commands at 200 Hz), the e-stop and the operator (reset_safety, the
    driver's ``home``). What reaches the driver is judged by when the bridge published it (the
    DDS source timestamp), faults by when the bridge logged them, never by when the busy probe
    took them. Watchdog bounds: from the last command the probe sent (or the last driver state
    the driver says it published) to the first 0 V the bridge published, not before the timeout
    and within timeout + 2 periods plus the delivery to the bridge (``VIEW_SLACK``).
"""

from __future__ import annotations

import math
import re
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import SLFM_PARAMS, Probe, Processes, Status, params_file, probe_node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from egeso_smc_ros.core.scenario import load_scenario  # noqa: E402
from egeso_smc_ros.core.simulation import simulate  # noqa: E402
from egeso_smc_ros.nodes.hardware_bridge import ESTOP_QOS  # noqa: E402
from egeso_smc_ros.nodes.messages import joint_state, stamp_ns  # noqa: E402
from egeso_smc_ros.nodes.qos import loop_qos  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.ros]

COMMAND_TOPIC = "forward_command_controller/commands"
RATE_HZ = 500.0
PERIOD = 1.0 / RATE_HZ
TIMEOUT = 0.05  # [s] command and measurement timeout of the bridge
VOLTAGE_LIMIT = 10.0
THETA_MAX = 0.3  # [rad] soft limit used in the real-time tests


def on_monotonic(system_s: float) -> float:
    """A time of the system clock (a DDS source timestamp, a ROS log line's stamp) on the
    monotonic clock, the one the tests mark their own steps with."""
    return system_s - (time.time() - time.monotonic())


def published_at(info: dict) -> float:
    """When the writer published a message (its DDS source timestamp), on the monotonic clock. A
    probe in a normal-priority process takes messages late on a busy machine (seen with a CPU
    burner: 100 ms and more); the publication time is the bridge's, which no lag of the probe
    moves."""
    return on_monotonic(info["source_timestamp"] * 1e-9)


@pytest.fixture(scope="module")
def probe(ros_domain: int) -> Iterator[Probe]:
    with probe_node("bridge_probe") as p:
        p.step = 0.005  # the rig runs at 500 Hz
        yield p


# ---------------------------------------------------------------- 1. closed loop, lockstep
@pytest.mark.parametrize("applied_voltage", ["forwarded", "driver_effort"])
def test_closed_loop_through_bridge_equals_core(probe: Probe, tmp_path: Path, applied_voltage: str) -> None:
    duration, step = 1.5, 0.001
    n = round(duration / step)
    scenario = load_scenario("slfm")
    ref = simulate(scenario.build_loop("proposed"), duration, step, mode="sampled")
    assert np.all(ref.w == 0.0)  # the disturbance pulse starts at 11 s: none in the window
    calibration = {"theta_units": "rad", "theta_sign": -1.0, "alpha_gain": 0.05, "alpha_offset": 0.12}
    calibration |= {"alpha_sign": -1.0}
    bridge = {"timing": "lockstep", "alpha_units": "volts", "command_type": "float64", **calibration}
    bridge["applied_voltage"] = applied_voltage
    driver = {"timing": "lockstep", "command_type": "float64", **calibration}
    extra = params_file(tmp_path, "bridge.yaml", {"hardware_bridge": bridge, "fake_driver": driver})
    args = ["--params-file", str(SLFM_PARAMS), "--params-file", str(extra)]

    measurement: dict[int, tuple[float, float]] = {}
    command: dict[int, float] = {}
    tip: dict[int, float] = {}
    deep = loop_qos(True, depth=10_000, keep_for_late_joiners=True)
    node = probe.node
    subs = [
        node.create_subscription(
            JointState,
            "measurement",
            lambda m: measurement.setdefault(stamp_ns(m.header.stamp), (m.position[0], m.effort[0])),
            deep,
        ),
        node.create_subscription(
            JointState, "command", lambda m: command.setdefault(stamp_ns(m.header.stamp), m.effort[0]), deep
        ),
        node.create_subscription(
            JointState,
            "joint_states",
            lambda m: tip.setdefault(stamp_ns(m.header.stamp), m.position[m.name.index("tip")]),
            deep,
        ),
    ]
    procs = Processes(tmp_path)
    try:
        # The bridge first, matched with the probe's joint_states subscription before the loop can
        # start (joint_states is published only while someone listens, as the simulator does).
        for name in ("hardware_bridge", "fake_driver"):
            procs.start_node(name, args)
        probe.spin_until(lambda: subs[2].get_publisher_count() > 0, 60.0, "the bridge's joint_states", procs)
        probe.spin_for(0.5)  # a head start for the bridge's own matching; nothing is judged on it
        # The controller before the nodes it answers: the probe's command subscription is matched
        # with it before the first command (its publishers keep a short history for late readers,
        # and a lockstep loop outruns discovery).
        procs.start_node("controller", args)
        probe.spin_until(lambda: subs[1].get_publisher_count() > 0, 60.0, "the controller's command", procs)
        for name in ("observer", "reference_generator"):
            procs.start_node(name, args)
        last = n * 1_000_000
        probe.spin_until(
            lambda: len(command) >= n + 1 and len(measurement) >= n + 1 and last in tip,
            120.0,
            f"{n + 1} samples, the last one's joint_states too",
            procs,
        )
        procs.check_alive()
    finally:
        codes = procs.stop()
        for sub in subs:
            node.destroy_subscription(sub)

    stamps = [k * 1_000_000 for k in range(n + 1)]
    assert all(s in measurement for s in stamps), sorted(set(stamps) - measurement.keys())[:5]
    theta = np.array([measurement[s][0] for s in stamps])
    effort = np.array([measurement[s][1] for s in stamps])
    u = np.array([command[s] for s in stamps])
    # joint_states is published only while someone listens (as the simulator does), and the
    # probe's subscription may match late on a loaded machine: compare the samples it got.
    tip_stamps = [k for k, s in enumerate(stamps) if s in tip]
    assert len(tip_stamps) >= 100 and tip_stamps[-1] == n, len(tip_stamps)
    alpha = np.array([tip[stamps[k]] for k in tip_stamps])
    d_theta = np.max(np.abs(theta - ref.x[: n + 1, 0]))
    d_u = np.max(np.abs(u - ref.u[: n + 1]))
    d_alpha = np.max(np.abs(alpha - ref.x[tip_stamps, 1]))
    print(
        f"\nbridge + fake driver vs core, {n + 1} samples: max |d theta| {d_theta}, max |d u| {d_u}, "
        f"max |d alpha| {d_alpha:.3g}; peak |u| {np.max(np.abs(u)):.3f} V"
    )
    assert d_theta == 0.0 and d_u == 0.0
    np.testing.assert_array_equal(effort[1:], u[:-1])
    assert effort[0] == 0.0
    assert d_alpha <= 1e-12
    # The loop did its work: theta inside the 2 % band of the 0.523 rad step by 1.5 s.
    assert np.max(np.abs(u)) > 0.5 and abs(theta[-1] - 0.523) < 0.02 * 0.523
    for name in procs.procs:
        assert "Traceback" not in procs.log(name), procs.log(name)
    assert all(c in (0, -signal.SIGINT) for c in codes.values()), codes


# ---------------------------------------------------------------- real time: actuation delay
@pytest.mark.parametrize("applied_voltage", ["driver_effort", "forwarded"])
def test_realtime_commands_reach_the_driver_a_constant_delay_after_their_sample(
    probe: Probe, tmp_path: Path, applied_voltage: str
) -> None:
    """The bridge (default ``actuation_delay_samples: 1``) and the fake driver in real time at
    500 Hz under a namespace of their own; the probe answers every measurement at once with a
    voltage of its own (no two alike). From the driver's own report of the voltage it held over
    each period (its JointState's effort): never the command answering the sample that opened
    the period (that would be released before its due sample), and the command answering the
    sample before it in some periods: how many is a figure of the machine, not of the code
    (38-43 % in a quiet CI run, over 99 % in others, 0.4 % beside another suite; the rest are
    commands later than a period, counted late by the bridge), so it is printed here and
    measured by bench/bench_bridge_actuation.py. The bridge's measurement effort equals what
    the driver held in some periods too, with either ``applied_voltage``."""
    ns = "/actuation"
    common = {"timing": "realtime", "rate_hz": RATE_HZ, "theta_units": "rad"}
    # Watchdogs are the rig's tests; here a stall while the probe's endpoints are discovered (a
    # 50 ms gap of the driver's samples was seen once) must not latch 0 V.
    bridge = {**common, "measurement_timeout": 1.0, "command_timeout": 1.0}
    bridge["applied_voltage"] = applied_voltage
    extra = params_file(tmp_path, "actuation.yaml", {"hardware_bridge": bridge, "fake_driver": common})
    args = ["--params-file", str(extra), "-r", f"__ns:={ns}"]
    sent: dict[int, float] = {}
    reported: dict[int, float] = {}  # the bridge's measurement effort
    held: dict[int, float] = {}  # the driver's
    node = probe.node
    pub = node.create_publisher(JointState, f"{ns}/command", loop_qos(True, depth=100))

    def answer(msg: JointState) -> None:
        stamp = stamp_ns(msg.header.stamp)
        reported.setdefault(stamp, msg.effort[0])
        if stamp not in sent:
            sent[stamp] = 0.01 + 1e-5 * len(sent)  # unique, 10-40 mV: the arm hardly moves
            pub.publish(joint_state(stamp, ("motor",), effort=(sent[stamp],)))

    subs = [
        node.create_subscription(JointState, f"{ns}/measurement", answer, loop_qos(True, depth=100)),
        node.create_subscription(
            JointState,
            f"{ns}/driver/joint_states",
            lambda m: held.setdefault(stamp_ns(m.header.stamp), m.effort[0]),
            loop_qos(True, depth=100),
        ),
    ]
    procs = Processes(tmp_path)
    try:
        procs.start_node("hardware_bridge", args)
        procs.start_node("fake_driver", args)
        # From the first voltage of the probe's the driver held (discovery may take a while).
        probe.spin_until(
            lambda: sum(1 for v in held.values() if v != 0.0) > 1600, 60.0, "3 s of commands", procs
        )
        procs.check_alive()
    finally:
        codes = procs.stop()
        for sub in subs:
            node.destroy_subscription(sub)
        node.destroy_publisher(pub)
    stamps = sorted(s for s in held if s in reported)
    stamps = stamps[next(i for i, s in enumerate(stamps) if held[s] != 0.0) + 100 :]  # past start-up
    delays, classified = [], []
    period_ns = round(1e9 / RATE_HZ)
    for j in range(2, len(stamps)):
        if stamps[j] - stamps[j - 2] != 2 * period_ns:
            continue  # a sample missing around j (the probe's view lost it): j - 1 is not the previous
        u = held[stamps[j]]  # held over the period that ended at sample j
        delays.append(next((d for d in (0, 1) if sent.get(stamps[j - 1 - d]) == u), None))
        classified.append(j)
    on_delay = delays.count(1) / len(delays)
    agree = sum(reported[s] == held[s] for s in stamps) / len(stamps)
    print(
        f"\nreal time through the bridge ({applied_voltage}): delay 1 in {100 * on_delay:.1f} % of"
        f" {len(delays)} periods; measurement effort = the voltage held in {100 * agree:.1f} %"
    )
    early = [j for j, d in zip(classified, delays, strict=True) if d == 0]
    context = (
        [
            [(stamps[i] - stamps[early[0]]) // 1_000_000, held[stamps[i]], sent.get(stamps[i])]
            for i in range(max(0, early[0] - 6), min(len(stamps), early[0] + 3))
        ]
        if early
        else []
    )
    assert not early, f"a command reached the driver before its due sample: {len(early)}, {context}"
    assert len(delays) > 100, f"only {len(delays)} periods classified"
    # Every voltage the driver held is one the probe sent, for an earlier sample: the path works
    # whatever the share on the constant delay, which is the machine's (0 % seen with a test
    # beside this one: the probe answers from a normal-priority process; a benchmark's figure).
    answered = {u: stamp for stamp, u in sent.items()}
    foreign = [(s, held[s]) for s in stamps if held[s] != 0.0 and answered.get(held[s], s) >= s]
    assert not foreign, f"voltages the probe did not send for an earlier sample: {foreign[:5]}"
    assert any(held[s] != 0.0 for s in stamps), "no voltage of the probe's reached the driver"
    assert agree > 0.0, "the measurement's effort was never the voltage the driver held"
    for name in procs.procs:
        assert "Traceback" not in procs.log(name), procs.log(name)
    assert all(c in (0, -signal.SIGINT) for c in codes.values()), codes


# ---------------------------------------------------------------- lifecycle
def test_managed_bridge_forwards_only_while_active(probe: Probe, tmp_path: Path) -> None:
    """``autostart: false``: the bridge waits for a lifecycle manager (here the probe, through
    the lifecycle services). Unconfigured: nothing reaches the driver; configure -> inactive:
    0 V every period and nothing else though commands of 2 V come; activate: the 2 V arrive
    (from 0 V first); deactivate: 0 V at once, then 0 V only; cleanup -> unconfigured: silence.
    A configure without a driver fails with the reason, the bridge stays unconfigured."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    ns = "/managed"
    common = {"timing": "realtime", "rate_hz": RATE_HZ, "theta_units": "rad"}
    bridge = {**common, "autostart": False, "measurement_timeout": 1.0, "command_timeout": 1.0}
    extra = params_file(tmp_path, "managed.yaml", {"hardware_bridge": bridge, "fake_driver": common})
    args = ["--params-file", str(extra), "-r", f"__ns:={ns}"]
    node = probe.node
    forwarded: list[tuple[float, float]] = []  # (published_at, value): the bridge's own time
    sub = node.create_subscription(
        Float64MultiArray,
        f"{ns}/{COMMAND_TOPIC}",
        lambda m, info: forwarded.append((published_at(info), m.data[0])),
        loop_qos(True, depth=1000),
    )
    pub = node.create_publisher(JointState, f"{ns}/command", loop_qos(True, depth=100))
    sender = node.create_timer(
        0.005, lambda: pub.publish(joint_state(time.time_ns(), ("motor",), effort=(2.0,)))
    )
    change = node.create_client(ChangeState, f"{ns}/hardware_bridge/change_state")
    get = node.create_client(GetState, f"{ns}/hardware_bridge/get_state")

    def transition(transition_id: int) -> bool:
        return probe.call(change, ChangeState.Request(transition=Transition(id=transition_id))).success

    def state() -> str:
        return probe.call(get, GetState.Request(), resend_after=2.0).current_state.label

    def since(t: float) -> list[float]:
        return [u for wall, u in forwarded if wall >= t]

    procs = Processes(tmp_path)
    try:
        procs.start_node("hardware_bridge", args)
        assert change.wait_for_service(timeout_sec=30.0) and get.wait_for_service(timeout_sec=30.0)
        # Refused ("create" no state has); once answered, answers reach this client.
        probe.answered_once(change, ChangeState.Request(transition=Transition(id=0)))
        assert state() == "unconfigured"
        # No driver yet: configure fails with its reason and changes nothing.
        assert not transition(Transition.TRANSITION_CONFIGURE)
        assert state() == "unconfigured"
        assert "configure: no driver publishing on /managed/driver/joint_states" in procs.log(
            "hardware_bridge"
        )
        procs.start_node("fake_driver", args)
        probe.spin_until(
            lambda: node.count_publishers(f"{ns}/driver/joint_states") > 0, 30.0, "driver", procs
        )
        probe.spin_for(1.0, procs)  # a window for what must not happen
        assert not forwarded, "an unconfigured bridge sent something"
        probe.spin_until(lambda: transition(Transition.TRANSITION_CONFIGURE), 10.0, "configure", procs)
        assert state() == "inactive"
        t_inactive = time.monotonic()
        probe.spin_until(lambda: len(since(t_inactive)) > 100, 20.0, "100 periods inactive", procs)
        zeros = since(t_inactive)
        assert set(zeros) == {0.0}, set(zeros)  # 0 V every period, nothing else
        t_active = time.monotonic()
        assert transition(Transition.TRANSITION_ACTIVATE) and state() == "active"
        probe.spin_until(lambda: 2.0 in since(t_active), 5.0, "2 V at the driver", procs)
        assert since(t_active)[0] == 0.0  # forwarding starts from 0 V
        t_requested = time.monotonic()
        assert transition(Transition.TRANSITION_DEACTIVATE)
        # Judged by when the bridge published, not by when the probe took it: a busy probe takes
        # 2 V sent before the request long after its answer (seen in CI: 21 of them).
        t_deactivated = time.monotonic()
        assert state() == "inactive"
        probe.spin_until(lambda: len(since(t_deactivated)) > 100, 20.0, "100 periods deactivated", procs)
        # Nothing but 0 V once the bridge has answered, and from the first 0 V the transition
        # sent on, 0 V only (at once: no voltage after it, whatever the probe's lag).
        assert set(since(t_deactivated)) == {0.0}, set(since(t_deactivated))
        during = since(t_requested)
        first_zero = during.index(0.0)
        assert set(during[first_zero:]) == {0.0}, during[: first_zero + 10]
        assert transition(Transition.TRANSITION_CLEANUP) and state() == "unconfigured"
        # What was in flight when it answered has arrived once the driver's topic was quiet for
        # 0.3 s (a bridge that kept sending fails here); then a window for what must not happen.
        probe.spin_until(
            lambda: forwarded[-1][0] < time.monotonic() - 0.3, 20.0, "the driver's topic quiet", procs
        )
        t_clean = time.monotonic()
        probe.spin_for(1.0, procs)
        assert not since(t_clean), "a cleaned-up bridge still sends"
        procs.check_alive()
    finally:
        codes = procs.stop()
        node.destroy_timer(sender)
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)
        node.destroy_client(change)
        node.destroy_client(get)
    for name in procs.procs:
        assert "Traceback" not in procs.log(name), procs.log(name)
    assert all(c in (0, -signal.SIGINT) for c in codes.values()), codes


# ---------------------------------------------------------------- real time: the rig
class Rig:
    """One bridge and one fake driver in real time, and the probe as controller and operator."""

    def __init__(self, probe: Probe, procs: Processes) -> None:
        self.probe, self.procs = probe, procs
        node = probe.node
        self.command: float | None = None
        self.alternate = True  # flip the sign every 0.1 s: theta stays near zero
        self.last_sent = -math.inf
        self.forwarded: list[tuple[float, float]] = []  # (published_at, value): the bridge's time
        self.applied: list[float] = []  # the voltage the driver reports on its JointState
        self.driver_state_walls: list[float] = []  # monotonic receipt of each driver JointState
        self.pub_command = node.create_publisher(JointState, "command", loop_qos(True, depth=100))
        self.pub_driver_state = node.create_publisher(JointState, "driver/joint_states", loop_qos(True, 100))
        self.pub_estop = node.create_publisher(Bool, "estop", ESTOP_QOS)
        node.create_subscription(
            Float64MultiArray,
            COMMAND_TOPIC,
            lambda m, info: self.forwarded.append((published_at(info), *m.data)),
            loop_qos(True, depth=1000),
        )
        node.create_subscription(
            JointState,
            "driver/joint_states",
            self.on_driver_state,
            loop_qos(False, 100),
        )
        self.reset_client = node.create_client(Trigger, "reset_safety")
        self.home_client = node.create_client(Trigger, "fake_driver/home")
        self.param_client = node.create_client(SetParameters, "fake_driver/set_parameters")
        node.create_timer(0.005, self.send)

    def on_driver_state(self, msg: JointState) -> None:
        self.applied.append(msg.effort[0])
        self.driver_state_walls.append(time.monotonic())

    def send(self) -> None:
        if self.command is None:
            return
        now = time.monotonic()
        sign = -1.0 if self.alternate and int(now * 10) % 2 else 1.0
        self.pub_command.publish(joint_state(time.time_ns(), ("motor",), effort=(sign * self.command,)))
        self.last_sent = now

    # ------------------------------------------------------------ operator
    def reset(self) -> tuple[bool, str]:
        res = self.probe.call(self.reset_client, Trigger.Request())
        return res.success, res.message

    def home(self) -> None:
        assert self.probe.call(self.home_client, Trigger.Request()).success

    def set_fault(self, mode: str) -> None:
        req = SetParameters.Request(
            parameters=[Parameter("fault", Parameter.Type.STRING, mode).to_parameter_msg()]
        )
        assert self.probe.call(self.param_client, req, resend_after=2.0).results[0].successful

    def estop(self, engaged: bool) -> None:
        self.pub_estop.publish(Bool(data=engaged))

    def recover(self) -> None:
        """Back to a healthy, reset loop at rest, with no command."""
        self.command = None
        self.estop(False)
        self.set_fault("none")
        self.home()
        self.fresh_states()
        accepted, reason = self.reset()
        assert accepted, reason

    def fresh_states(self, count: int = 25) -> None:
        """Until ``count`` driver states published after now have arrived (the bridge, which
        takes the same publishes, has them too, within ``STATE_VIEW_LAG``): what the driver was
        told (home, no fault) is what the bridge sees."""
        mark = len(self.driver_state_walls)
        self.probe.spin_until(
            lambda: len(self.driver_state_walls) >= mark + count, 10.0, f"{count} driver states", self.procs
        )
        self.probe.spin_for(STATE_VIEW_LAG)

    # ------------------------------------------------------------ observations
    def forwarded_since(self, t: float) -> list[float]:
        return [u for wall, u in self.forwarded if wall >= t]

    def first_forwarded(self, t: float, pred: Callable[[float], bool]) -> tuple[float, float] | None:
        return next(((w, u) for w, u in self.forwarded if w >= t and pred(u)), None)

    def wait_forwarded(
        self, t: float, pred: Callable[[float], bool], what: str, timeout: float = 5.0
    ) -> float:
        """Monotonic time the driver got the first voltage since t with ``pred``."""
        hit = self.probe.spin_until(lambda: self.first_forwarded(t, pred), timeout, what, self.procs)
        return hit[0]

    def status(self, since: float, pred: Callable[[Status], bool], what: str, timeout: float = 5.0) -> Status:
        def found() -> Status | None:
            return next((s for s in self.probe.statuses("hardware_bridge", since) if pred(s)), None)

        return self.probe.spin_until(found, timeout, what, self.procs)

    def said_at(self, cause: str, after: float) -> float:
        """When the bridge logged ``cause`` last (the time on its log line, the system clock, on
        this process's monotonic clock), waiting for a line stamped after ``after``. The bridge
        logs a fault just after it has published the fault's first 0 V."""

        def stamp() -> float | None:
            found = re.findall(
                rf"\[(\d+\.\d+)\] \[[^\]]*hardware_bridge\]: {re.escape(cause)}",
                self.procs.log("hardware_bridge"),
            )
            t = on_monotonic(float(found[-1])) if found else -math.inf
            return t if t >= after else None

        return self.probe.spin_until(stamp, 5.0, f"the bridge's log line {cause!r}", self.procs)

    def log_count(self, cause: str) -> int:
        """Log lines of the bridge that start with ``cause`` (the fault's own line, not the
        lines of its clearing or of a reset)."""
        return self.procs.log("hardware_bridge").count(f"]: {cause}")


@pytest.fixture(scope="module")
def rig(probe: Probe, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    folder = tmp_path_factory.mktemp("rig")
    common = {"timing": "realtime", "rate_hz": RATE_HZ, "theta_units": "counts", "theta_offset": 1000.0}
    common |= {"alpha_gain": 0.05}
    bridge = {
        **common,
        "alpha_units": "volts",
        "voltage_limit": VOLTAGE_LIMIT,
        "command_timeout": TIMEOUT,
        "measurement_timeout": TIMEOUT,
        "theta_min": -THETA_MAX,
        "theta_max": THETA_MAX,
        "alpha_limit": 0.3,
        "max_theta_jump": 0.2,
        "max_alpha_jump": 0.2,
    }
    extra = params_file(folder, "rig.yaml", {"hardware_bridge": bridge, "fake_driver": common})
    procs = Processes(folder)
    procs.start_node("hardware_bridge", ["--params-file", str(extra)])
    procs.start_node("fake_driver", ["--params-file", str(extra)])
    r = Rig(probe, procs)
    try:
        probe.spin_until(lambda: len(r.applied) > 100, 60.0, "the fake driver's state", procs)
        for client in (r.reset_client, r.home_client, r.param_client):
            assert client.wait_for_service(timeout_sec=20.0), client.srv_name
        probe.spin_until(lambda: r.pub_estop.get_subscription_count() > 0, 20.0, "estop subscriber", procs)
        yield r
        for name in procs.procs:
            assert "Traceback" not in procs.log(name), procs.log(name)
    finally:
        procs.stop()


#: What the delivery of the last input to the bridge adds to its reaction (the bridge itself
#: reacts within 2 periods; its 0 V is timed by its own publication).
VIEW_SLACK = 0.05


#: How much later than the bridge the probe may see the same driver state: both subscribe to one
#: publish, but the probe's spin is busy with its own 200 Hz commands (seen in CI: 5.1 ms).
STATE_VIEW_LAG = 0.010


def check_watchdog_bound(last_input: float, zero_at: float) -> str:
    """From the last input (the probe's last command as it sent it, or the driver's last state as
    the driver says it published it) to the bridge's 0 V (its publication, or its log line of the
    latch): not before the timeout — the bridge got the input no earlier — and within timeout +
    2 periods of the bridge's ticks, plus the input's delivery to the bridge."""
    seen = zero_at - last_input
    lower = TIMEOUT - 0.005
    assert seen > lower, f"0 V {seen * 1e3:.1f} ms after the last input: before the timeout"
    assert seen <= TIMEOUT + 2 * PERIOD + VIEW_SLACK, f"0 V only {seen * 1e3:.1f} ms after the last input"
    return f"{seen * 1e3:.1f} ms (timeout {TIMEOUT * 1e3:.0f} ms + 2 periods + deliveries)"


def alive(u: float) -> bool:
    return u != 0.0


def dead(u: float) -> bool:
    return u == 0.0


# ---------------------------------------------------------------- 2. command watchdog
def test_command_watchdog_fires_and_fresh_command_resumes(rig: Rig) -> None:
    rig.recover()
    rig.command = 1.0
    start = time.monotonic()
    rig.wait_forwarded(start, lambda u: abs(u) == 1.0, "1 V forwarded")
    rig.probe.spin_for(0.3)
    lines = rig.log_count("command timeout (50 ms): holding 0 V")
    rig.command = None
    rig.probe.spin_for(0.02)  # let the probe's last command leave
    stop = rig.last_sent
    zero_at = rig.wait_forwarded(stop, dead, "0 V after the commands stopped")
    cause = "command timeout (50 ms): holding 0 V"
    status = rig.status(stop, lambda s: cause in s.message, "the timeout on /diagnostics")
    bound = check_watchdog_bound(stop, zero_at)
    rig.probe.spin_until(
        lambda: len(rig.forwarded_since(zero_at)) > 100, 10.0, "100 periods after the first 0 V", rig.procs
    )
    held = rig.forwarded_since(zero_at)
    assert all(u == 0.0 for u in held)  # forwarded every period, 0 V
    latest = rig.probe.statuses("hardware_bridge")[-1]
    if latest.values.get("latched"):
        # A driver stall on a loaded machine latched a measurement fault meanwhile (a real
        # fault, correctly held): clear it, so that what follows is about the command alone.
        print(f"\nnote: {latest.values['latched']} latched during the test; reset before resuming")
        rig.probe.spin_for(0.2)
        assert rig.reset()[0]
    else:
        assert status.level == 1 and status.message == cause  # WARN: the watchdog does not latch
    # Not latched: a fresh command resumes without a reset.
    rig.command = -2.0
    rig.wait_forwarded(time.monotonic(), lambda u: abs(u) == 2.0, "commands resumed")
    assert rig.log_count("command timeout (50 ms): holding 0 V") == lines + 1  # once, not per period
    rig.command = None
    print(f"\ncommand watchdog: the driver had 0 V {bound} after the probe's last command")


# ---------------------------------------------------------------- 3. measurement faults
@pytest.mark.parametrize(
    ("fault", "cause"),
    [("freeze", "measurement stale"), ("nan", "measurement non-finite"), ("spike", "measurement jump")],
)
def test_measurement_faults_latch_and_reset_only_when_clear(rig: Rig, fault: str, cause: str) -> None:
    rig.recover()
    rig.command = 1.0
    rig.wait_forwarded(time.monotonic(), alive, "voltage forwarded")
    lines = rig.log_count(cause)
    injected = time.monotonic()
    rig.set_fault(fault)
    rig.wait_forwarded(injected, dead, f"0 V after {fault}")
    rig.status(injected, lambda s: s.level == 2 and cause in s.message, f"ERROR {cause}")
    latched = rig.said_at(cause, injected)
    if fault != "spike":  # a spike is over at the next sample; the others persist
        refused = rig.reset()
        assert not refused[0] and cause in refused[1], refused
    if fault == "freeze":
        # From the driver's own word on when its last state went out (the monotonic clock is the
        # same in every process) to the bridge's on when it latched (its log line, just after the
        # latch's first 0 V): not the probe's receipts, and not the first 0 V since the injection,
        # which a starved probe's own commands can make a command timeout (seen in CI).
        said = re.findall(r"last state published at monotonic ([0-9.]+) s", rig.procs.log("fake_driver"))
        assert said, rig.procs.log("fake_driver")[-2000:]
        print(f"\nmeasurement watchdog: 0 V {check_watchdog_bound(float(said[-1]), latched)}")
    rig.set_fault("none")
    cleared = time.monotonic()
    rig.probe.spin_for(0.3)  # a window for what must not happen: voltage while latched
    rig.fresh_states()  # and the bridge has the clean measurements
    # The cause is gone, the fault stays latched: 0 V until the reset. Judged by the bridge's
    # own times (its log line of the fault, its publications), not by the probe's receipts: a
    # busy probe takes a voltage sent before the fault well after it was sent, and a starved
    # probe's own commands can time out before the fault (both seen with a CPU burner).
    held = [u for w, u in rig.forwarded if w >= latched]
    assert held and all(u == 0.0 for u in held), "voltage before the reset"
    rig.probe.spin_until(lambda: rig.forwarded_since(cleared), 10.0, "forwarding while latched", rig.procs)
    accepted, reason = rig.reset()
    assert accepted and cause in reason, reason
    rig.wait_forwarded(time.monotonic(), alive, "voltage after the reset")
    assert rig.log_count(cause) == lines + 1, rig.procs.log("hardware_bridge")[-2000:]  # once
    rig.command = None


# ---------------------------------------------------------------- 4. soft limit
def test_soft_limit_latches_and_resets_only_when_back_inside(rig: Rig) -> None:
    rig.recover()
    rig.alternate = False
    lines = rig.log_count("soft limit: theta")
    try:
        rig.command = 3.0  # drives theta past THETA_MAX in about 0.1 s
        start = time.monotonic()
        driven = rig.wait_forwarded(start, lambda u: u == 3.0, "3 V forwarded")
        zero_at = rig.wait_forwarded(driven, dead, "0 V at the soft limit")
        status = rig.status(start, lambda s: s.level == 2 and "soft limit" in s.message, "ERROR soft limit")
        assert re.search(
            rf"soft limit: theta = 0\.\d+ rad outside \[-{THETA_MAX}, {THETA_MAX}\]", status.message
        )
        rig.probe.spin_for(0.3)  # commands keep coming: nothing gets through
        assert all(u == 0.0 for w, u in rig.forwarded if w >= zero_at)
        accepted, reason = rig.reset()
        assert not accepted and "soft limit: theta" in reason, reason  # the arm rests beyond the limit
        assert rig.log_count("soft limit: theta") == lines + 1  # once for the whole episode
        rig.command = None
        rig.home()  # the operator brings the arm back
        rig.fresh_states()  # the bridge has seen it back inside
        accepted, reason = rig.reset()
        assert accepted and "soft limit: theta" in reason, reason
        rig.alternate, rig.command = True, 0.5
        rig.wait_forwarded(time.monotonic(), alive, "voltage after the reset")
    finally:
        rig.alternate, rig.command = True, None


# ---------------------------------------------------------------- 5. e-stop
def test_estop_wins_over_everything(rig: Rig) -> None:
    rig.recover()
    rig.command = 1.0
    rig.wait_forwarded(time.monotonic(), alive, "voltage forwarded")
    rig.probe.spin_for(0.1)
    pressed = time.monotonic()
    rig.estop(True)
    zero_at = rig.wait_forwarded(pressed, dead, "0 V after the e-stop")
    status = rig.status(pressed, lambda s: s.values.get("estop") == "True", "e-stop on /diagnostics")
    assert status.level == 2 and status.message.startswith("e-stop engaged")
    # Fresh commands, healthy measurements, resets: nothing but 0 V while it is engaged.
    for _ in range(3):
        rig.probe.spin_for(0.1)
        assert rig.reset() == (False, "reset refused: e-stop engaged")
    rig.estop(False)
    rig.probe.spin_for(0.3)
    assert all(u == 0.0 for w, u in rig.forwarded if w >= zero_at)  # released: still latched
    accepted, reason = rig.reset()
    assert accepted and "e-stop engaged" in reason, reason
    rig.wait_forwarded(time.monotonic(), alive, "voltage after the reset")
    print(f"\ne-stop: 0 V at the driver {(zero_at - pressed) * 1e3:.1f} ms after the probe published it")
    assert zero_at - pressed < 0.1  # forwarded from the e-stop callback, not at a later tick
    rig.command = None


# ---------------------------------------------------------------- 6. property
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 10.0, -10.0, 10.5, 0.0]),
    st.floats(-3.0, 3.0),
)
#: Raw driver readings: anything, or near the rig's zero (1000 counts, 0 V), which pass.
RAW = st.one_of(VALUES, st.floats(995.0, 1005.0))
COMMANDS = st.tuples(st.just("command"), VALUES, st.integers(1, 20))  # bursts of 1-20
STEP = st.one_of(
    COMMANDS,
    COMMANDS,
    COMMANDS,
    st.tuples(st.just("driver_state"), st.tuples(RAW, st.one_of(VALUES, st.just(0.0))), st.integers(1, 5)),
    st.tuples(st.just("estop"), st.booleans(), st.just(1)),
    st.tuples(st.just("reset"), st.none(), st.just(1)),
    st.tuples(st.just("wait"), st.floats(0.0, 0.08), st.just(1)),  # up to past the timeouts
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@example(steps=[("command", 1.0, 5), ("wait", 0.02, 1), ("command", 20.0, 3), ("wait", 0.02, 1)])
@given(steps=st.lists(STEP, min_size=5, max_size=25))
def test_nothing_unsafe_reaches_the_driver(rig: Rig, steps: list) -> None:
    rig.recover()
    start = time.monotonic()
    n_applied = len(rig.applied)
    for kind, value, burst in steps:
        for _ in range(burst):
            if kind == "command":
                rig.pub_command.publish(joint_state(time.time_ns(), ("motor",), effort=(value,)))
            elif kind == "driver_state":
                raw = joint_state(time.time_ns(), ("servo", "tip"), value, effort=(0.0, 0.0))
                rig.pub_driver_state.publish(raw)
            elif kind == "estop":
                rig.estop(value)
            elif kind == "reset":
                rig.reset()
            else:
                rig.probe.spin_for(value)
        rig.probe.executor.spin_once(timeout_sec=0.0)
    rig.estop(False)
    # What the steps caused has arrived once 25 periods forwarded after them have.
    end = time.monotonic()
    rig.probe.spin_until(
        lambda: len(rig.forwarded_since(end)) >= 25, 10.0, "25 periods after the steps", rig.procs
    )
    rig.procs.check_alive()
    sent = rig.forwarded_since(start)
    assert sent, "nothing forwarded"
    bad = [u for u in sent if not (math.isfinite(u) and abs(u) <= VOLTAGE_LIMIT)]
    assert not bad, bad[:5]
    applied = rig.applied[n_applied:]
    assert all(math.isfinite(u) and abs(u) <= VOLTAGE_LIMIT for u in applied)
    print(f"\n{len(steps)} steps: {len(sent)} voltages forwarded, {sum(u != 0.0 for u in sent)} non-zero")
