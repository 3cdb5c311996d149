"""hardware_bridge: the real manipulator behind the loop topics, in the simulator's place.

Talks to the hardware driver through the ros2_control conventions: reads the driver's
``sensor_msgs/JointState`` (``driver_state_topic``; joint_state_broadcaster publishes
``/joint_states``), converts and calibrates theta (encoder counts or rad) and alpha (strain-gauge
volts through a gain such as Quanser's K_GAGE, or rad), and publishes what the plant simulator
publishes towards the observer: ``measurement`` (name [servo], position [theta], effort [the
voltage applied over the previous period]) and ``joint_states`` (servo, tip). It takes
``command`` (the controller's voltage) and forwards the safe voltage of the safety layer
(core/safety.py) to the driver as ``std_msgs/Float64MultiArray`` (forward_command_controller)
or ``std_msgs/Float64`` on ``command_topic``.

Safety: saturation (``voltage_limit``), optional slew limit, command watchdog, measurement
watchdog (stale, non-finite, jumping), soft limits on theta and |alpha|, e-stop input
``estop`` (std_msgs/Bool, reliable, transient local) and the ``reset_safety`` service
(std_srvs/Trigger), accepted only once every latched fault's cause has cleared. Every fault is
logged once and on /diagnostics with its cause; the safe output is 0 V.

One command source (``single_command_source``, default true): ``command`` is accepted from one
publisher, the first seen after activation, told by its GID (nodes/command_source.py); another
publisher's commands are refused, counted, logged as an error naming its node and reported on
/diagnostics at once (ERROR). ``reset_safety`` lets a new publisher take over once the source has
left the graph; deactivate/activate lets the next publisher take over in any case.

Lifecycle (a managed node, as a robot stack's lifecycle manager expects): ``configure`` checks
that the driver publishes its state and creates the topics, timers and services; ``activate``
starts forwarding from 0 V with a fresh safety layer (the e-stop's state kept); ``deactivate``
sends 0 V and forwards nothing else; ``cleanup`` stops every timer and sends nothing more;
``shutdown`` sends 0 V first. A bridge that is not active never forwards anything but 0 V
(configured and inactive, it sends 0 V every period; unconfigured, nothing). The topics and
services are created at the first ``configure`` and kept until the node ends: destroying a
subscription whose messages the EventsExecutor still holds crashed the process (SIGSEGV, or a
publish on a destroyed publisher) when a driver published at 500 Hz through a cleanup. A
transition the current state does not have is refused (``success: false``, one line in the
log), never fatal (nodes/lifecycle.py). ``autostart`` (default true) configures and activates
the bridge by itself as soon as the driver is there, for use without a manager (``ros2 run``).

Timing:

- ``realtime`` (hardware): the command answering sample k goes to the driver when the driver's
  sample k + ``actuation_delay_samples`` arrives (default 1: with the next sample), so the driver
  applies every command the same number of periods after its sample whatever the loop's
  latency, up to that many periods (core/actuation.py); a later command goes at once and is
  counted late. ``actuation_delay_samples: 0`` forwards each command as it arrives: the least
  delay, but it jitters by a period with the latency, and with a quantized theta that jitter
  made the SLFM overshoot 8-10 % instead of 0.6 % (bench/bench_bridge_actuation.py). A wall
  timer at ``rate_hz`` forwards the safe voltage in every period that had none, so watchdogs
  and e-stop act even when no command comes (0 V within the timeout plus two periods).
- ``lockstep`` (a simulated driver that owns sim time and steps once per command, such as the
  test's fake driver): exactly one voltage per new command stamp; times are the stamps; the
  watchdogs on time are off, as in the plant simulator's lockstep.
"""

from __future__ import annotations

import math
import time
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import Trigger

from ..core.actuation import ActuationDelay
from ..core.calibration import Calibration
from ..core.errors import ConfigurationError
from ..core.plant import SLFM_JOINTS
from ..core.safety import SafetyLayer, SafetyLimits
from ..core.sampled import NANOSECONDS
from .command_source import CommandGate
from .diagnostics import ERROR, OK, WARN, Diagnostics, ThrottledLog
from .lifecycle import refuse_unavailable_transitions
from .messages import JointReader, JointStateMessage, stamp_ns, steady_clock
from .parameters import LOCKSTEP, TIMING_MODES, declare_bool, declare_float, declare_int, declare_string
from .qos import loop_qos, loop_subscription_qos
from .realtime import declare_realtime_parameters
from .recorded import RecordedPublisher, published_counts
from .runner import run_node

#: Where measurement's effort (the voltage applied over the last period) comes from.
APPLIED_VOLTAGE = ("driver_effort", "forwarded")
COMMAND_TYPES = ("float64_multi_array", "float64")
THETA_UNITS = ("rad", "counts")
ALPHA_UNITS = ("rad", "volts")
#: The e-stop: the last state is kept for a late subscriber and never lost.
ESTOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LEVELS = {"ok": OK, "warn": WARN, "error": ERROR}


class HardwareBridge(LifecycleNode):
    """Driver JointState -> ``measurement``; ``command`` -> safety layer -> driver command."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(kwargs.pop("node_name", "hardware_bridge"), **kwargs)
        self.autostart = declare_bool(
            self,
            "autostart",
            True,
            "configure and activate by itself once the driver is there (false: wait for a lifecycle "
            "manager's transitions)",
        )
        self.timing = declare_string(
            self, "timing", "realtime", "realtime (hardware) or lockstep", TIMING_MODES
        )
        self.realtime = declare_realtime_parameters(self, self.timing)  # applied by the runner
        rate = declare_float(self, "rate_hz", 1000.0, 1.0, 20000.0, "forwarding rate [Hz]", read_only=True)
        self.dt = 1.0 / rate
        self.output_joint = declare_string(
            self, "output_joint", "servo", "joint name of theta in measurement"
        )
        self.input_joint = declare_string(self, "input_joint", "motor", "joint name of the voltage command")
        self.theta_joint = declare_string(self, "theta_joint", "servo", "driver joint of the motor angle")
        self.alpha_joint = declare_string(
            self, "alpha_joint", "tip", "driver joint of the tip deflection ('' = no deflection sensor)"
        )
        # Non-finite values are passed on: the safety layer judges them.
        self.driver_reader = JointReader(
            (self.theta_joint, self.alpha_joint) if self.alpha_joint else (self.theta_joint,)
        )
        self.theta_reader = JointReader((self.theta_joint,))
        self.command_reader = JointReader((self.input_joint,))
        self.theta_cal = self.declare_theta_calibration()
        self.alpha_cal = self.declare_alpha_calibration()
        self.limits = self.declare_limits()
        self.safety = SafetyLayer(self.limits)
        state_topic = declare_string(self, "driver_state_topic", "driver/joint_states", "driver JointState")
        command_topic = declare_string(
            self, "command_topic", "forward_command_controller/commands", "driver voltage command topic"
        )
        self.command_type = declare_string(
            self, "command_type", COMMAND_TYPES[0], "driver command message type", COMMAND_TYPES
        )
        publish_joint_states = declare_bool(
            self, "publish_joint_states", True, "publish the calibrated joint_states (servo, tip)"
        )
        self.applied_voltage = declare_string(
            self,
            "applied_voltage",
            APPLIED_VOLTAGE[0],
            "the voltage in measurement's effort: 'driver_effort' = the effort of theta_joint in the "
            "driver's JointState, which must be the voltage it applied [V] (exact; the forwarded "
            "voltage while the driver gives none); 'forwarded' = the last voltage forwarded when the "
            "sample arrives (exact in lockstep, and in real time with actuation_delay_samples >= 1 for a "
            "driver that applies a voltage from its next tick; with 0 one period early "
            "whenever the loop latency is close to the period, which destabilised the SLFM loop here)",
            APPLIED_VOLTAGE,
        )

        lockstep = self.timing == LOCKSTEP
        delay = declare_int(
            self,
            "actuation_delay_samples",
            1,
            0,
            100,
            "real time: a command goes to the driver with the driver's sample this many samples after "
            "the one it answers (a constant actuation delay; 0 = as it arrives, jittering with the "
            "loop's latency); lockstep forwards each command as it arrives",
        )
        self.actuation = ActuationDelay(0 if lockstep else delay)
        self.single_command_source = declare_bool(
            self,
            "single_command_source",
            True,
            "accept command from one publisher only, the first seen after activation (told by its "
            "GID); the others' commands are refused, logged and counted on /diagnostics",
        )
        self.command_gate: CommandGate | None = None
        self.state_topic, self.command_topic = state_topic, command_topic
        self.publish_joint_states = publish_joint_states
        self.msg_measurement = JointStateMessage((self.output_joint,))
        self.msg_joint_states = JointStateMessage(SLFM_JOINTS)
        self.log = ThrottledLog(self)
        self.forwarding_timers: list[Any] = []  # what configure starts and cleanup stops
        self.configured = self.active = False
        self.estop_engaged = False
        self._reset_counters()
        refuse_unavailable_transitions(self)
        if self.autostart:
            self._autostart_timer = self.create_timer(0.2, self.autostart_step, clock=steady_clock())
            self.autostart_step()

    def _reset_counters(self) -> None:
        self.u_forwarded = 0.0  # held by the driver since the last forward
        self.forwarded = 0
        self.forwarded_this_period = False
        self.last_command_ns: int | None = None
        self.last_sample_ns: int | None = None
        self.measurements = 0
        self.max_abs_forwarded = 0.0

    # ------------------------------------------------------------ lifecycle
    def autostart_step(self) -> None:
        """Without a manager: configure once the driver is there, then activate."""
        if not self.configured:
            self.trigger_configure()
        if self.configured and not self.active:
            self.trigger_activate()
        if self.active:
            self.destroy_timer(self._autostart_timer)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        state_topic = self.resolve_topic_name(self.state_topic)
        if self.count_publishers(state_topic) == 0:
            self.log.warn("configure", f"configure: no driver publishing on {state_topic}")
            return TransitionCallbackReturn.FAILURE
        if self.forwarding_timers:
            self._reset_counters()
            for timer in self.forwarding_timers:
                timer.reset()
        else:
            self._create_entities()
        self.configured = True
        self.get_logger().info("configured: 0 V until activated")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # Forwarding starts from 0 V: no command yet, whatever came before; the e-stop stays.
        self.safety = SafetyLayer(self.limits)
        if self.estop_engaged:
            self.safety.set_estop(self.now_for_safety(), True)
        self.actuation = ActuationDelay(self.actuation.delay)
        if self.command_gate is not None:
            self.command_gate.release(only_if_gone=False)  # the first publisher from now on
        return self._switch(True, "active: forwarding the safe command")

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._switch(False, "inactive: 0 V")

    def _switch(self, active: bool, message: str) -> TransitionCallbackReturn:
        """Start or stop forwarding; 0 V goes to the driver at once either way."""
        self.active = active
        self.forward(0.0)
        self.get_logger().info(message)
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop()
        self.get_logger().info("cleaned up: sending nothing")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        if self.configured:
            self.forward(0.0)
            self._stop()
        return TransitionCallbackReturn.SUCCESS

    def _stop(self) -> None:
        """Unconfigured: the timers stop and the callbacks ignore what still arrives (the
        entities stay: see the module's docstring)."""
        for timer in self.forwarding_timers:
            timer.cancel()
        self.configured = False

    def close(self) -> None:
        """At the process's end (the runner calls it): 0 V to the driver, if it can be sent."""
        if self.configured:
            self.active = False
            self.forward(0.0)

    def destroy_node(self) -> None:
        self._stop()
        if self.command_gate is not None:
            self.command_gate.destroy()  # it holds the node: before the node goes
            self.command_gate = None
        super().destroy_node()

    def _create_entities(self) -> None:
        lockstep = self.timing == LOCKSTEP
        qos = loop_subscription_qos(lockstep)
        self._reset_counters()
        # As the simulator's recorded topics: a late or lagging recorder loses no sample.
        self.pub_measurement = RecordedPublisher(self, JointState, "measurement")
        self.pub_joint_states = (
            RecordedPublisher(self, JointState, "joint_states") if self.publish_joint_states else None
        )
        msg_type = Float64MultiArray if self.command_type == COMMAND_TYPES[0] else Float64
        # Reliable: forward_command_controller subscribes with the system default (reliable) QoS.
        self.pub_driver = self.create_publisher(
            msg_type, self.command_topic, loop_qos(True, depth=100 if lockstep else 5)
        )
        self.diagnostics = Diagnostics(self, "hardware_bridge", self.timing, "hardware")
        steady = steady_clock()
        # Best effort in real time accepts a reliable or best-effort driver publisher.
        self.create_subscription(JointState, self.state_topic, self.on_driver_state, qos)
        self._command_subscription(qos)
        self.create_subscription(Bool, "estop", self.on_estop, ESTOP_QOS)
        self.create_service(Trigger, "reset_safety", self.on_reset)
        self.forwarding_timers = [self.create_timer(1.0, self.publish_diagnostics, clock=steady)]
        if not lockstep:
            self.forwarding_timers.append(self.create_timer(self.dt, self.on_timer, clock=steady))
        self.get_logger().info(
            f"{self.timing}: {self.state_topic} -> measurement, command -> {self.command_topic} "
            f"({self.command_type}), |u| <= {self.limits.upper:g} V"
        )

    def _command_subscription(self, qos: Any) -> None:
        if not self.single_command_source:
            self.create_subscription(JointState, "command", self.on_command, qos, raw=True)
            return
        # Gone after a command timeout of silence (lockstep: a second; time stands still there).
        silence = self.limits.command_timeout or 1.0
        self.command_gate = CommandGate(
            self, JointState, "command", self.on_command, qos, self.publish_diagnostics, silence
        )

    def now_for_safety(self) -> float:
        return self.now() if self.timing != LOCKSTEP else (self.last_sample_ns or 0) / NANOSECONDS

    # ------------------------------------------------------------ parameters
    def declare_theta_calibration(self) -> Calibration:
        units = declare_string(self, "theta_units", "rad", "driver units of theta", THETA_UNITS)
        cpr = declare_int(self, "theta_counts_per_rev", 4096, 1, 10**9, "encoder counts per revolution")
        offset = declare_float(
            self,
            "theta_offset",
            0.0,
            -1e12,
            1e12,
            "driver reading at theta = 0 [driver units]",
            read_only=True,
        )
        sign = self.declare_sign("theta_sign")
        return Calibration(2.0 * math.pi / cpr if units == "counts" else 1.0, offset, sign)

    def declare_alpha_calibration(self) -> Calibration:
        units = declare_string(self, "alpha_units", "rad", "driver units of alpha", ALPHA_UNITS)
        gain = declare_float(
            self,
            "alpha_gain",
            1.0,
            -1e6,
            1e6,
            "volts: rad per V of the strain gauge (K_GAGE)",
            read_only=True,
        )
        if units == "volts" and gain == 0.0:
            raise ConfigurationError("parameter alpha_gain: must be non-zero for alpha_units volts")
        offset = declare_float(
            self,
            "alpha_offset",
            0.0,
            -1e12,
            1e12,
            "driver reading at alpha = 0 [driver units]",
            read_only=True,
        )
        sign = self.declare_sign("alpha_sign")
        return Calibration(gain if units == "volts" else 1.0, offset, sign)

    def declare_sign(self, name: str) -> float:
        sign = declare_float(self, name, 1.0, -1.0, 1.0, "+1 or -1: direction of the driver's axis", True)
        if sign not in (-1.0, 1.0):
            raise ConfigurationError(f"parameter {name}: must be 1 or -1, got {sign}")
        return sign

    def declare_limits(self) -> SafetyLimits:
        def opt(name: str, default: float, high: float, text: str) -> float | None:
            value = declare_float(self, name, default, 0.0, high, f"{text} (0 = off)", read_only=True)
            return value or None

        voltage = declare_float(
            self, "voltage_limit", 10.0, 0.01, 1000.0, "|u| limit [V] (DAC range)", read_only=True
        )
        slew = opt("slew_rate", 0.0, 1e9, "largest change of the voltage [V/s]")
        command_timeout = opt("command_timeout", 0.05, 60.0, "0 V after this long without a command [s]")
        measurement_timeout = opt("measurement_timeout", 0.05, 60.0, "fault after this long without data [s]")
        jump_theta = opt("max_theta_jump", 0.2, 1e3, "fault on |d theta| between samples above [rad]")
        jump_alpha = opt("max_alpha_jump", 0.2, 1e3, "fault on |d alpha| between samples above [rad]")
        theta_min = declare_float(self, "theta_min", -1.5, -1e9, 1e9, "soft limit: least theta [rad]", True)
        theta_max = declare_float(self, "theta_max", 1.5, -1e9, 1e9, "soft limit: largest theta [rad]", True)
        alpha_limit = opt("alpha_limit", 0.3, 1e3, "soft limit: largest |alpha| [rad]")
        if self.timing == LOCKSTEP:  # time stands still between commands: as the simulator
            command_timeout = measurement_timeout = None
        jump = None
        if jump_theta or jump_alpha:
            jump = (jump_theta or math.inf, jump_alpha or math.inf)
        if not self.alpha_joint:
            alpha_limit = None
        return SafetyLimits(
            voltage_limit=voltage,
            slew_rate=slew,
            command_timeout=command_timeout,
            measurement_timeout=measurement_timeout,
            measurement_jump=jump,
            theta_limits=(theta_min, theta_max),
            alpha_limit=alpha_limit,
        )

    # ------------------------------------------------------------ time
    def now(self) -> float:
        return time.monotonic()

    def clock_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------------ inputs
    def on_driver_state(self, msg: JointState) -> None:
        """Calibrate, check, publish ``measurement`` and ``joint_states``."""
        if not self.configured:
            return  # a sample delivered after cleanup
        try:
            raw = self.driver_reader.read(msg, "position", require_finite=False)
        except ValueError as exc:
            self.log.warn("driver_state", f"driver state: dropped ({exc})")
            return
        theta = self.theta_cal.position(raw[0])
        alpha = self.alpha_cal.position(raw[1]) if self.alpha_joint else 0.0
        ns = stamp_ns(msg.header.stamp)
        if ns == 0 and self.timing != LOCKSTEP:  # an unstamped driver: the time it arrived
            ns = self.clock_ns()
        t = ns / NANOSECONDS if self.timing == LOCKSTEP else self.now()
        if self.timing == LOCKSTEP and self.last_sample_ns is not None and ns < self.last_sample_ns:
            return  # older than the sample in hand
        self.safety.on_measurement(t, theta, alpha)
        self.measurements += 1
        self.last_sample_ns = ns
        # The voltage the driver held over the period that ended at this sample: read before the
        # pending command goes out, which the driver applies from now on.
        applied = self.voltage_applied(msg) if math.isfinite(theta) else 0.0
        if self.command_gate is not None:
            self.command_gate.poll()  # a command announced before it could be taken
        due = self.actuation.on_sample(ns)
        if due is not None:
            # The driver's deadline first: the command due with this sample, judged by the safety
            # layer with this sample's checks already made.
            self.safety.on_command(*due)
            self.forward(self.safety.output(t))
        if math.isfinite(theta):
            # The observer sees what the simulator gives it: theta, and the voltage the driver held
            # over the period that ended at this sample.
            self.pub_measurement.publish(self.msg_measurement.fill(ns, (theta,), effort=(applied,)))
        if self.pub_joint_states is not None:  # as every recorded topic: whether anyone listens yet or not
            velocity: tuple[float, ...] = ()
            try:
                rates = self.driver_reader.read(msg, "velocity", require_finite=False) if msg.velocity else []
                if rates:
                    velocity = (
                        self.theta_cal.rate(rates[0]),
                        self.alpha_cal.rate(rates[1]) if self.alpha_joint else 0.0,
                    )
            except ValueError:
                velocity = ()
            self.pub_joint_states.publish(self.msg_joint_states.fill(ns, (theta, alpha), velocity))
        if self.handle_events():
            self.publish_diagnostics()

    def voltage_applied(self, msg: JointState) -> float:
        """The voltage the driver held over the period that ended at the sample of ``msg``."""
        if self.applied_voltage == "driver_effort":
            try:
                effort = self.theta_reader.read_one(msg, "effort", require_finite=False)
            except ValueError:
                effort = math.nan
            if math.isfinite(effort):
                return effort
            why = f"driver state: no finite effort of {self.theta_joint}: using the forwarded voltage"
            self.log.warn("driver_effort", why)
            return self.u_forwarded
        # Exact in lockstep (one voltage per sample) and with a delay (forwarded only when a
        # sample arrives, after this is read); without, a command forwarded after the
        # driver's tick but before its sample arrives here is counted one period early.
        return self.u_forwarded

    def on_command(self, data: bytes) -> None:
        if not self.configured:
            return
        try:
            msg = self.command_reader.decode(data)
            u = self.command_reader.read_one(msg, "effort", require_finite=False)
        except ValueError as exc:
            self.log.warn("command", f"command: dropped ({exc})")
            return
        if self.timing == LOCKSTEP:
            ns = msg.stamp_ns
            if self.last_command_ns is not None and ns <= self.last_command_ns:
                return  # an answer to a re-sent sample: the driver already stepped on it
            self.last_command_ns = ns
            t = ns / NANOSECONDS
        else:
            t = self.now()
            if not self.actuation.on_command(msg.stamp_ns, t, u):
                return  # held until its sample is due
        self.safety.on_command(t, u)
        self.forward(self.safety.output(t))

    def on_estop(self, msg: Bool) -> None:
        t = self.now_for_safety()
        self.estop_engaged = bool(msg.data)
        self.safety.set_estop(t, self.estop_engaged)
        if not self.configured:
            return  # kept for the next activation
        if self.timing != LOCKSTEP:
            self.forward(self.safety.output(t))  # 0 V at once, not at the next tick
        elif self.handle_events():
            self.publish_diagnostics()

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        t = self.now_for_safety()
        response.success, response.message = self.safety.reset(t)
        if self.command_gate is not None and self.command_gate.source.refused:
            # Another publisher is waiting: hand over if the source is gone, else say why not.
            response.message += f"; {self.command_gate.release(only_if_gone=True)}"
        self.handle_events()
        self.publish_diagnostics()
        return response

    # ------------------------------------------------------------ output
    def on_timer(self) -> None:
        """Real time: forward the safe voltage in every period that had no command (0 V while
        configured but not active)."""
        if self.command_gate is not None:
            self.command_gate.poll()
        if not self.active:
            self.forward(0.0)
        elif not self.forwarded_this_period:
            self.forward(self.safety.output(self.now()))
        self.forwarded_this_period = False

    def forward(self, u: float) -> None:
        """Send u (the safety layer's output) to the driver; 0 V unless active, nothing unless
        configured."""
        if not self.configured:
            return
        if not self.active or not (math.isfinite(u) and self.limits.lower <= u <= self.limits.upper):
            u = 0.0  # not active, or a value the layer never gives: the driver never gets it
        if self.command_type == COMMAND_TYPES[0]:
            self.pub_driver.publish(Float64MultiArray(data=[u]))
        else:
            self.pub_driver.publish(Float64(data=u))
        self.u_forwarded = u
        self.forwarded += 1
        self.forwarded_this_period = True
        self.max_abs_forwarded = max(self.max_abs_forwarded, abs(u))
        if self.handle_events():
            self.publish_diagnostics()

    # ------------------------------------------------------------ faults
    def handle_events(self) -> bool:
        """Log each safety event once; True when a new fault is to go to /diagnostics at once."""
        events = self.safety.drain_events()
        if not events:
            return False
        logger = self.get_logger()
        for event in events:
            if event.kind == "fault":
                # One call site per severity: rclpy refuses a severity change at one site.
                if event.latching:
                    logger.error(event.message)
                else:
                    logger.warning(event.message)
            elif event.kind == "refused":
                logger.warning(event.message)
            else:
                logger.info(event.message)
        return any(e.kind == "fault" for e in events)

    def publish_diagnostics(self) -> None:
        t = self.now_for_safety()
        status = self.safety.status(t)
        level, message = LEVELS[status.level], status.message if status.holding_zero else "forwarding"
        alarm = self.command_gate.alarm() if self.command_gate is not None else None
        if alarm is not None:
            level, message = ERROR, alarm if status.level == "ok" else f"{alarm}; {message}"
        values = {
            "timing": self.timing,
            "lifecycle": "active" if self.active else "inactive",
            "output_V": status.output if self.active else 0.0,
            "voltage_limit_V": self.limits.upper,
            "max_abs_forwarded_V": self.max_abs_forwarded,
            "estop": status.estop,
            "latched": ", ".join(f.key for f in status.latched),
            "active": ", ".join(f.key for f in status.active),
            "command_age_s": math.nan if status.command_age is None else status.command_age,
            "measurement_age_s": math.nan if status.measurement_age is None else status.measurement_age,
            "saturation_active": status.saturated,
            "slew_limited": status.slew_limited,
            "forwarded": self.forwarded,
            "actuation_delay_samples": self.actuation.delay,
            "late_commands": self.actuation.late,
            "measurements": self.measurements,
            "dropped_messages": sum(self.log.counts.values()),
            **published_counts(*(p for p in (self.pub_measurement, self.pub_joint_states) if p is not None)),
            **(self.command_gate.values() if self.command_gate is not None else {}),
            **{f"faults {key}": n for key, n in sorted(status.fault_counts.items())},
        }
        self.diagnostics.publish(level, message, values, self.last_sample_ns or None)


def main(args: list[str] | None = None) -> int:
    return run_node(HardwareBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
