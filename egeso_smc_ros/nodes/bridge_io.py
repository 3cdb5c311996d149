"""The hardware bridge's state between the driver and the controller: no ROS in here.

The safety rules are the one safety layer's (core/safety.py); this module holds what the bridge
adds around it, for nodes/hardware_bridge.py to wire to the topics:

- :class:`DriverCalibration`: the driver's readings (encoder counts or rad, strain-gauge volts
  or rad) as theta and alpha in rad, and their rates.
- :func:`safety_limits`: the safety layer's limits from the bridge's parameters (0 turns a
  watchdog or limit off; lockstep has no watchdogs on time, as the plant simulator).
- :class:`DriverReader`: the driver's JointState read by joint name, calibrated; and
  :func:`driver_command`, the message the driver takes.
- :class:`BridgeState`: which sample and command are in hand, when a command goes to the driver,
  and what the driver may be sent.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from std_msgs.msg import Float64, Float64MultiArray

from ..core.actuation import ActuationDelay
from ..core.calibration import Calibration
from ..core.errors import ConfigurationError
from ..core.safety import SafetyLayer, SafetyLimits, SafetyStatus
from ..core.sampled import NANOSECONDS
from .diagnostics import ERROR, OK, WARN
from .messages import JointReader
from .node_parameters import COMMAND_TYPES, BridgeParameters

#: The safety layer's status levels as /diagnostics levels.
LEVELS = {"ok": OK, "warn": WARN, "error": ERROR}


@dataclass(frozen=True)
class DriverCalibration:
    """The driver's theta and alpha readings in rad (alpha 0 without a deflection sensor)."""

    theta: Calibration
    alpha: Calibration
    has_alpha: bool = True

    @staticmethod
    def from_parameters(params: BridgeParameters) -> DriverCalibration:
        """From the bridge's parameters; ConfigurationError for a sign not +-1 or a zero gain."""
        for name in ("theta_sign", "alpha_sign"):
            if getattr(params, name) not in (-1.0, 1.0):
                raise ConfigurationError(f"parameter {name}: must be 1 or -1, got {getattr(params, name)}")
        if params.alpha_units == "volts" and params.alpha_gain == 0.0:
            raise ConfigurationError("parameter alpha_gain: must be non-zero for alpha_units volts")
        counts = params.theta_units == "counts"
        theta_scale = 2.0 * math.pi / params.theta_counts_per_rev if counts else 1.0
        alpha_scale = params.alpha_gain if params.alpha_units == "volts" else 1.0
        return DriverCalibration(
            Calibration(theta_scale, params.theta_offset, params.theta_sign),
            Calibration(alpha_scale, params.alpha_offset, params.alpha_sign),
            bool(params.alpha_joint),
        )

    def positions(self, raw: Sequence[float]) -> tuple[float, float]:
        """(theta, alpha) [rad] of the driver's positions (theta's joint first)."""
        return self.theta.position(raw[0]), self.alpha.position(raw[1]) if self.has_alpha else 0.0

    def rates(self, raw: Sequence[float]) -> tuple[float, float]:
        """(theta', alpha') [rad/s] of the driver's velocities."""
        return self.theta.rate(raw[0]), self.alpha.rate(raw[1]) if self.has_alpha else 0.0


class DriverReader:
    """The driver's ``sensor_msgs/JointState`` by joint name (theta's joint, and alpha's unless
    there is no deflection sensor), calibrated. Non-finite values are passed on: the safety
    layer judges them."""

    def __init__(
        self, theta_joint: str, alpha_joint: str, calibration: DriverCalibration, effort_applied: bool = True
    ) -> None:
        self.theta_joint, self.effort_applied = theta_joint, effort_applied
        self.joints = JointReader((theta_joint, alpha_joint) if alpha_joint else (theta_joint,))
        self.theta_only = JointReader((theta_joint,))
        self.calibration = calibration

    @staticmethod
    def from_parameters(params: BridgeParameters) -> DriverReader:
        """The reader the bridge's parameters describe (ConfigurationError as
        :meth:`DriverCalibration.from_parameters`)."""
        calibration = DriverCalibration.from_parameters(params)
        effort_applied = params.applied_voltage == "driver_effort"
        return DriverReader(params.theta_joint, params.alpha_joint, calibration, effort_applied)

    def positions(self, msg: Any) -> tuple[float, float]:
        """(theta, alpha) [rad]; ValueError for a message without the joints."""
        return self.calibration.positions(self.joints.read(msg, "position", require_finite=False))

    def velocities(self, msg: Any) -> tuple[float, ...]:
        """(theta', alpha') [rad/s], or () when the driver gives none (or unreadable ones)."""
        try:
            rates = self.joints.read(msg, "velocity", require_finite=False) if msg.velocity else []
        except ValueError:
            return ()
        return self.calibration.rates(rates) if rates else ()

    def effort(self, msg: Any) -> float:
        """The effort of theta's joint (the voltage the driver applied), NaN when it has none."""
        try:
            return self.theta_only.read_one(msg, "effort", require_finite=False)
        except ValueError:
            return math.nan

    def applied_voltage(self, msg: Any, forwarded: float) -> tuple[float, bool]:
        """(the voltage the driver held over the period that ended at this sample, whether the
        driver gave no finite effort where it was to and ``forwarded`` stands in).

        With ``effort_applied`` (applied_voltage: driver_effort) the effort of theta's joint,
        exact; else the last voltage forwarded: exact in lockstep (one voltage per sample) and
        with an actuation delay (forwarded only when a sample arrives, after this is read);
        without, a command forwarded after the driver's tick but before its sample arrives is
        counted one period early."""
        if not self.effort_applied:
            return forwarded, False
        effort = self.effort(msg)
        return (effort, False) if math.isfinite(effort) else (forwarded, True)


#: The driver's command message by ``command_type``.
COMMAND_MESSAGES: dict[str, type] = {COMMAND_TYPES[0]: Float64MultiArray, COMMAND_TYPES[1]: Float64}


def driver_command(command_type: str, u: float) -> Float64MultiArray | Float64:
    """The driver's voltage command: forward_command_controller's array, or one Float64."""
    return Float64MultiArray(data=[u]) if command_type == COMMAND_TYPES[0] else Float64(data=u)


def log_events(logger: Any, events: Sequence[tuple[str, str, bool]]) -> bool:
    """Log each of :meth:`BridgeState.events` at its severity; True if one is a fault."""
    for severity, message, _ in events:
        # One call site per severity: rclpy refuses a severity change at one site.
        if severity == "error":
            logger.error(message)
        elif severity == "warning":
            logger.warning(message)
        else:
            logger.info(message)
    return any(fault for _, _, fault in events)


def safety_limits(params: BridgeParameters, lockstep: bool) -> SafetyLimits:
    """The safety layer's limits: 0 turns a watchdog, the slew limit or a jump check off; lockstep
    has no watchdogs on time (time stands still between commands, as in the simulator)."""
    command_timeout = params.command_timeout or None
    measurement_timeout = params.measurement_timeout or None
    if lockstep:
        command_timeout = measurement_timeout = None
    jump = None
    if params.max_theta_jump or params.max_alpha_jump:
        jump = (params.max_theta_jump or math.inf, params.max_alpha_jump or math.inf)
    return SafetyLimits(
        voltage_limit=params.voltage_limit,
        slew_rate=params.slew_rate or None,
        command_timeout=command_timeout,
        measurement_timeout=measurement_timeout,
        measurement_jump=jump,
        theta_limits=(params.theta_min, params.theta_max),
        alpha_limit=(params.alpha_limit or None) if params.alpha_joint else None,
    )


class BridgeState:
    """What the bridge holds between the driver and the controller, and its rules.

    Times given to the safety layer are the stamps in lockstep, the wall clock (s, monotonic)
    in real time (:meth:`safety_time`). The e-stop's state outlives an activation.
    """

    def __init__(self, limits: SafetyLimits, lockstep: bool, actuation_delay: int) -> None:
        self.limits, self.lockstep = limits, lockstep
        self.safety = SafetyLayer(limits)
        self.actuation = ActuationDelay(0 if lockstep else actuation_delay)
        self.estop_engaged = False
        self.reset_counters()

    def reset_counters(self) -> None:
        """A new configuration: nothing forwarded, no sample or command in hand."""
        self.u_forwarded = 0.0  # held by the driver since the last forward
        self.forwarded = 0
        self.forwarded_this_period = False
        self.last_command_ns: int | None = None
        self.last_sample_ns: int | None = None
        self.measurements = 0
        self.max_abs_forwarded = 0.0

    def activate(self, wall: float) -> None:
        """Forwarding starts from 0 V: a fresh safety layer (no command yet, whatever came
        before; the e-stop stays) and a fresh actuation delay."""
        self.safety = SafetyLayer(self.limits)
        if self.estop_engaged:
            self.safety.set_estop(self.safety_time(wall), True)
        self.actuation = ActuationDelay(self.actuation.delay)

    def safety_time(self, wall: float) -> float:
        """The safety layer's time now: the last sample's stamp in lockstep, else ``wall``."""
        return (self.last_sample_ns or 0) / NANOSECONDS if self.lockstep else wall

    def set_estop(self, wall: float, engaged: bool) -> float:
        """Engage or release the e-stop; the safety layer's time it happened at."""
        t = self.safety_time(wall)
        self.estop_engaged = engaged
        self.safety.set_estop(t, engaged)
        return t

    # ------------------------------------------------------------ the driver's samples
    def sample_stamp(self, ns: int, clock_ns: Callable[[], int]) -> int:
        """The stamp of a driver sample: its own, or for an unstamped one in real time the
        time it arrived (``clock_ns``, the node's clock)."""
        return clock_ns() if ns == 0 and not self.lockstep else ns

    def sample_time(self, ns: int, wall: float) -> float:
        """The safety layer's time of the sample stamped ``ns`` arriving at ``wall``."""
        return ns / NANOSECONDS if self.lockstep else wall

    def accept_sample(self, ns: int, t: float, theta: float, alpha: float) -> bool:
        """Check a driver sample (the safety layer's measurement checks); False for a lockstep
        sample older than the one in hand (dropped)."""
        if self.lockstep and self.last_sample_ns is not None and ns < self.last_sample_ns:
            return False
        self.safety.on_measurement(t, theta, alpha)
        self.measurements += 1
        self.last_sample_ns = ns
        return True

    def due_with_sample(self, ns: int, t: float) -> float | None:
        """The safe voltage of the command due with the sample ``ns`` (the driver's deadline
        first: judged with this sample's checks made), or None when none is due."""
        due = self.actuation.on_sample(ns)
        if due is None:
            return None
        self.safety.on_command(*due)
        return self.safety.output(t)

    # ------------------------------------------------------------ the controller's commands
    def on_command(self, stamp_ns: int, u: float, wall: float) -> float | None:
        """The safe voltage to forward now for the command ``u`` answering ``stamp_ns``, or None:
        an answer to a re-sent lockstep sample (the driver already stepped on it), or a
        real-time command held until its sample is due."""
        if self.lockstep:
            if self.last_command_ns is not None and stamp_ns <= self.last_command_ns:
                return None
            self.last_command_ns = stamp_ns
            t = stamp_ns / NANOSECONDS
        else:
            t = wall
            if not self.actuation.on_command(stamp_ns, t, u):
                return None
        self.safety.on_command(t, u)
        return self.safety.output(t)

    # ------------------------------------------------------------ to the driver
    def period_voltage(self, active: bool, wall: float) -> float | None:
        """Real time, at the end of a period: 0 V while not active; else the safe voltage if
        nothing was forwarded in the period, or None."""
        if not active:
            return 0.0
        return None if self.forwarded_this_period else self.safety.output(wall)

    def driver_voltage(self, u: float, active: bool) -> float:
        """What the driver is sent for u (the safety layer's output), counted: 0 V unless active,
        and 0 V for a value the layer never gives (non-finite, beyond the limit)."""
        if not active or not (math.isfinite(u) and self.limits.lower <= u <= self.limits.upper):
            u = 0.0
        self.u_forwarded = u
        self.forwarded += 1
        self.forwarded_this_period = True
        self.max_abs_forwarded = max(self.max_abs_forwarded, abs(u))
        return u

    def events(self) -> list[tuple[str, str, bool]]:
        """The safety layer's new events as (log severity, message, is a fault): a latching fault
        is an error, another fault or a refusal a warning, the rest information."""
        out = []
        for event in self.safety.drain_events():
            fault = event.kind == "fault"
            severity = (
                "error"
                if fault and event.latching
                else "warning"
                if fault or event.kind == "refused"
                else "info"
            )
            out.append((severity, event.message, fault))
        return out

    def summary(self, status: SafetyStatus, alarm: str | None) -> tuple[int, str]:
        """The /diagnostics level and message: the safety layer's while it holds 0 V, else
        "forwarding"; a command-source ``alarm`` makes it an ERROR."""
        level, message = LEVELS[status.level], status.message if status.holding_zero else "forwarding"
        if alarm is not None:
            level, message = ERROR, alarm if status.level == "ok" else f"{alarm}; {message}"
        return level, message

    def report(self, status: SafetyStatus, active: bool) -> dict[str, Any]:
        """The bridge's /diagnostics values from the safety layer's ``status``, in their order."""
        return {
            "lifecycle": "active" if active else "inactive",
            "output_V": status.output if active else 0.0,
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
        }
