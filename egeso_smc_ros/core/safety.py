"""The safety layer between a controller's voltage and the actuator.

One implementation, used by the hardware bridge (wall time) and by the plant simulator (wall time
in real time, sample time in lockstep). Every method takes the time explicitly: the layer holds
no clock, so it is tested with exact times and behaves the same under sim time and wall time.

What it does
------------
- saturation to the voltage range (default +-10 V, the SRV02 DAC range) and an optional slew-rate
  limit on the commanded voltage;
- command watchdog: no fresh command within ``command_timeout`` -> 0 V; a fresh command resumes
  (not latched). A non-finite command -> 0 V until the next finite one (not latched);
- measurement watchdog: no valid measurement within ``measurement_timeout``, a non-finite
  measurement, or a jump between consecutive measurements beyond ``measurement_jump`` -> 0 V
  and a latched fault;
- soft limits on theta and |alpha| -> 0 V and a latched fault;
- e-stop input -> 0 V at once, latched; it wins over everything (a reset is refused while it is
  engaged);
- :meth:`SafetyLayer.reset` clears the latched faults, and only once every one of their causes
  has cleared.

Faults drive the output to 0 V at once (the slew limit does not delay the safe state); leaving
them, the output ramps from 0 V under the slew limit. Each change of a condition is reported
once as a :class:`SafetyEvent` (:meth:`SafetyLayer.drain_events`), so a node logs a fault once,
not per sample; :meth:`SafetyLayer.status` is the view for /diagnostics.

Before the first command or measurement arrives the layer holds 0 V too, but that is start-up,
not a fault: those two conditions (:data:`STARTUP`) are events of kind ``waiting`` and leave the
status at ``ok``, so that a clean run's /diagnostics list no fault. A command or measurement
that stops *after* the first one is a fault (timeout, stale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .errors import ConfigurationError

# ---------------------------------------------------------------- fault keys
ESTOP = "estop"
SOFT_LIMIT = "soft_limit"
MEASUREMENT_STALE = "measurement_stale"
MEASUREMENT_INVALID = "measurement_invalid"
MEASUREMENT_JUMP = "measurement_jump"
NO_MEASUREMENT = "no_measurement"
COMMAND_TIMEOUT = "command_timeout"
COMMAND_INVALID = "command_invalid"
NO_COMMAND = "no_command"

#: Faults that stay (and hold 0 V) until :meth:`SafetyLayer.reset` once their cause has cleared.
LATCHING = frozenset({ESTOP, SOFT_LIMIT, MEASUREMENT_STALE, MEASUREMENT_INVALID, MEASUREMENT_JUMP})
#: Conditions of the command path: they hold 0 V while true and end by themselves.
COMMAND_CONDITIONS = frozenset({COMMAND_TIMEOUT, COMMAND_INVALID, NO_COMMAND})
#: Waiting for the first command or measurement: 0 V, but start-up, not a fault.
STARTUP = frozenset({NO_COMMAND, NO_MEASUREMENT})


def _optional_positive(value: float | None, name: str) -> float | None:
    if value is None:
        return None
    out = _number(value, name)
    if not out > 0.0:
        raise ConfigurationError(f"safety.{name}: must be > 0 (or None = off), got {out}")
    return out


def _number(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigurationError(f"safety.{name}: expected a number, got {value!r}")
    out = float(value)
    if math.isnan(out):
        raise ConfigurationError(f"safety.{name}: must not be NaN")
    return out


def _pair(value: object, name: str) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigurationError(f"safety.{name}: expected a pair of numbers, got {value!r}")
    return _number(value[0], f"{name}[0]"), _number(value[1], f"{name}[1]")


@dataclass(frozen=True)
class SafetyLimits:
    """Limits and timeouts of the safety layer; ``None`` switches a check off.

    Parameters
    ----------
    voltage_limit
        A number L: the output stays in [-L, L] V (default 10 V, the DAC limit). A pair
        (lower, upper): an asymmetric range containing 0 V (the scenario's saturation in the
        simulator); infinite bounds mean no saturation (simulation only).
    slew_rate
        Largest change of the commanded output [V/s]; a fault still gives 0 V at once.
    command_timeout
        0 V when the last command is older than this [s].
    measurement_timeout
        Latched fault when the last valid measurement is older than this [s]; with it on, the
        output is also 0 V until the first measurement.
    measurement_jump
        (max |d theta|, max |d alpha|) between consecutive measurements [rad]; ``inf`` for one
        channel leaves it unchecked.
    theta_limits
        (min, max) of theta [rad]: outside -> latched soft-limit fault.
    alpha_limit
        Largest |alpha| [rad]: beyond -> latched soft-limit fault.
    """

    voltage_limit: float | tuple[float, float] = 10.0
    slew_rate: float | None = None
    command_timeout: float | None = 0.05
    measurement_timeout: float | None = None
    measurement_jump: tuple[float, float] | None = None
    theta_limits: tuple[float, float] | None = None
    alpha_limit: float | None = None
    lower: float = field(init=False, repr=False)
    upper: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.voltage_limit, (tuple, list)):
            lower, upper = _pair(self.voltage_limit, "voltage_limit")
            if not lower <= 0.0 <= upper or not lower < upper:
                raise ConfigurationError(
                    "safety.voltage_limit: need lower <= 0 <= upper and lower < upper, "
                    f"got ({lower}, {upper})"
                )
        else:
            limit = _number(self.voltage_limit, "voltage_limit")
            if not limit > 0.0:
                raise ConfigurationError(f"safety.voltage_limit: must be > 0, got {limit}")
            lower, upper = -limit, limit
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        for name in ("slew_rate", "command_timeout", "measurement_timeout", "alpha_limit"):
            object.__setattr__(self, name, _optional_positive(getattr(self, name), name))
        if self.slew_rate is not None and math.isinf(self.slew_rate):
            object.__setattr__(self, "slew_rate", None)
        if self.measurement_jump is not None:
            jumps = _pair(self.measurement_jump, "measurement_jump")
            if not (jumps[0] > 0.0 and jumps[1] > 0.0):
                raise ConfigurationError(f"safety.measurement_jump: both must be > 0, got {jumps}")
            object.__setattr__(self, "measurement_jump", jumps)
        if self.theta_limits is not None:
            low, high = _pair(self.theta_limits, "theta_limits")
            if not low < high:
                raise ConfigurationError(f"safety.theta_limits: need min < max, got ({low}, {high})")
            object.__setattr__(self, "theta_limits", (low, high))

    def clip(self, u: float) -> float:
        """u saturated to the voltage range (the same operation as the core's Saturation)."""
        return min(max(u, self.lower), self.upper)


@dataclass(frozen=True)
class Fault:
    """One condition that holds the output at 0 V: its key, cause (one line) and start time."""

    key: str
    cause: str
    since: float

    @property
    def latching(self) -> bool:
        return self.key in LATCHING


@dataclass(frozen=True)
class SafetyEvent:
    """A change worth one log line: ``fault`` (a condition began), ``waiting`` (holding 0 V
    until the first command or measurement, :data:`STARTUP`), ``cleared`` (a condition ended),
    ``reset`` (latched faults cleared) or ``refused`` (a reset was refused)."""

    t: float
    kind: str
    key: str
    message: str
    latching: bool = False


@dataclass(frozen=True)
class SafetyStatus:
    """What /diagnostics shows of the layer at one time."""

    t: float
    output: float
    active: tuple[Fault, ...]
    latched: tuple[Fault, ...]
    estop: bool
    saturated: bool
    slew_limited: bool
    command_age: float | None
    measurement_age: float | None
    fault_counts: dict[str, int]

    @property
    def holding_zero(self) -> bool:
        return bool(self.active or self.latched)

    @property
    def waiting(self) -> bool:
        """Holding 0 V only because no command or measurement has come yet (start-up)."""
        return bool(self.active) and not self.latched and all(f.key in STARTUP for f in self.active)

    @property
    def level(self) -> str:
        """``error`` with a latched fault, ``warn`` with an active condition other than waiting
        for the first input (:data:`STARTUP`), else ``ok``."""
        if self.latched:
            return "error"
        return "warn" if any(f.key not in STARTUP for f in self.active) else "ok"

    @property
    def message(self) -> str:
        """The causes, latched first, each once; ``ok`` when there is none."""
        latched = {f.key for f in self.latched}
        causes: list[str] = []
        for f in (*self.latched, *(f for f in self.active if f.key not in latched)):
            if f.cause not in causes:
                causes.append(f.cause)
        return "; ".join(causes) if causes else "ok"


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class SafetyLayer:
    """Safe voltage from the latest command, measurement and e-stop state.

    Parameters
    ----------
    limits
        The :class:`SafetyLimits`.

    Notes
    -----
    Times are seconds on one monotonic clock (or sim time); a time earlier than the previous
    one is treated as no time passing.
    """

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self._command: float | None = None
        self.last_command_time: float | None = None
        self._command_problem: str | None = None
        self.last_measurement_time: float | None = None
        self._measurement: tuple[float, float] | None = None
        self._measurement_problems: dict[str, str] = {}
        self._estop = False
        self._active: dict[str, Fault] = {}
        self._latched: dict[str, Fault] = {}
        self._events: list[SafetyEvent] = []
        self._counts: dict[str, int] = {}
        self._out_t: float | None = None
        self._out_u = 0.0
        self._saturated = False
        self._slew_limited = False

    # ------------------------------------------------------------ inputs
    def on_command(self, t: float, u: float) -> None:
        """A command u [V] received at t. Non-finite -> 0 V until the next finite command."""
        u = float(u)
        if _finite(u):
            self._command, self.last_command_time, self._command_problem = u, t, None
        else:
            self._command = None
            self._command_problem = f"command non-finite ({u}): holding 0 V"
        self._update(t)

    def on_measurement(self, t: float, theta: float, alpha: float = 0.0) -> None:
        """A measurement (theta, alpha) [rad] received (or sampled) at t."""
        theta, alpha = float(theta), float(alpha)
        lim = self.limits
        problems: dict[str, str] = {}
        if not _finite(theta, alpha):
            problems[MEASUREMENT_INVALID] = f"measurement non-finite: theta = {theta}, alpha = {alpha}"
        else:
            if lim.measurement_jump is not None and self._measurement is not None:
                d_theta = abs(theta - self._measurement[0])
                d_alpha = abs(alpha - self._measurement[1])
                if d_theta > lim.measurement_jump[0]:
                    problems[MEASUREMENT_JUMP] = (
                        f"measurement jump: |d theta| = {d_theta:.4g} rad > {lim.measurement_jump[0]:.4g} rad"
                    )
                elif d_alpha > lim.measurement_jump[1]:
                    problems[MEASUREMENT_JUMP] = (
                        f"measurement jump: |d alpha| = {d_alpha:.4g} rad > {lim.measurement_jump[1]:.4g} rad"
                    )
            if lim.theta_limits is not None and not lim.theta_limits[0] <= theta <= lim.theta_limits[1]:
                low, high = lim.theta_limits
                problems[SOFT_LIMIT] = f"soft limit: theta = {theta:.4g} rad outside [{low:.4g}, {high:.4g}]"
            elif lim.alpha_limit is not None and abs(alpha) > lim.alpha_limit:
                problems[SOFT_LIMIT] = (
                    f"soft limit: |alpha| = {abs(alpha):.4g} rad above {lim.alpha_limit:.4g}"
                )
            self._measurement = (theta, alpha)
            self.last_measurement_time = t
        self._measurement_problems = problems
        self._update(t)

    def set_estop(self, t: float, engaged: bool) -> None:
        """The e-stop input: engaged -> 0 V at once and a latched fault."""
        self._estop = bool(engaged)
        self._update(t)

    def reset(self, t: float) -> tuple[bool, str]:
        """Clear the latched faults if every cause has cleared; (accepted, one-line reason)."""
        self._update(t)
        if ESTOP in self._active:
            return self._refuse(t, "reset refused: e-stop engaged")
        pending = [self._active[k].cause for k in self._latched if k in self._active]
        if pending:
            return self._refuse(t, "reset refused: " + "; ".join(pending))
        if not self._latched:
            return True, "reset: no latched fault"
        cleared = ", ".join(f.cause for f in self._latched.values())
        self._latched.clear()
        message = f"reset: cleared {cleared}"
        self._events.append(SafetyEvent(t, "reset", "reset", message))
        return True, message

    def _refuse(self, t: float, message: str) -> tuple[bool, str]:
        self._events.append(SafetyEvent(t, "refused", "reset", message))
        return False, message

    # ------------------------------------------------------------ output
    def output(self, t: float) -> float:
        """The safe voltage at t: finite, within the voltage range and (unless a fault just
        set 0 V) within the slew limit of the previous output."""
        self._update(t)
        lim = self.limits
        previous_t = self._out_t
        self._saturated = self._slew_limited = False
        if self._active or self._latched or self._command is None:
            u = 0.0
        else:
            u = lim.clip(self._command)
            self._saturated = u != self._command
            if lim.slew_rate is not None:
                dt = 0.0 if previous_t is None else max(0.0, t - previous_t)
                step = lim.slew_rate * dt
                limited = min(max(u, self._out_u - step), self._out_u + step)
                self._slew_limited = limited != u
                u = limited
        if not (math.isfinite(u) and lim.lower <= u <= lim.upper):  # cannot happen; never send it
            u = 0.0
        self._out_t = t if previous_t is None else max(t, previous_t)
        self._out_u = u
        return u

    @property
    def saturated(self) -> bool:
        """Whether the last output was clipped by the voltage range."""
        return self._saturated

    def command_fresh(self, t: float) -> bool:
        """Whether the command watchdog lets the last command through at t."""
        self._update(t)
        return not COMMAND_CONDITIONS & self._active.keys()

    # ------------------------------------------------------------ faults
    def status(self, t: float) -> SafetyStatus:
        self._update(t)
        age = None if self.last_command_time is None else max(0.0, t - self.last_command_time)
        m_age = None if self.last_measurement_time is None else max(0.0, t - self.last_measurement_time)
        return SafetyStatus(
            t=t,
            output=self._out_u,
            active=tuple(self._active.values()),
            latched=tuple(self._latched.values()),
            estop=self._estop,
            saturated=self._saturated,
            slew_limited=self._slew_limited,
            command_age=age,
            measurement_age=m_age,
            fault_counts=dict(self._counts),
        )

    def drain_events(self) -> list[SafetyEvent]:
        """The events since the previous call, oldest first."""
        events, self._events = self._events, []
        return events

    def _conditions(self, t: float) -> dict[str, str]:
        lim = self.limits
        out: dict[str, str] = {}
        if self._estop:
            out[ESTOP] = "e-stop engaged"
        if self._command_problem is not None:
            out[COMMAND_INVALID] = self._command_problem
        elif self.last_command_time is None:
            out[NO_COMMAND] = "no command yet: holding 0 V"
        elif lim.command_timeout is not None and t - self.last_command_time > lim.command_timeout:
            out[COMMAND_TIMEOUT] = f"command timeout ({lim.command_timeout * 1e3:.0f} ms): holding 0 V"
        if lim.measurement_timeout is not None:
            if self.last_measurement_time is None:
                out[NO_MEASUREMENT] = "no measurement yet: holding 0 V"
            elif t - self.last_measurement_time > lim.measurement_timeout:
                out[MEASUREMENT_STALE] = (
                    f"measurement stale: none for more than {lim.measurement_timeout * 1e3:.0f} ms"
                )
        out.update(self._measurement_problems)
        return out

    def _update(self, t: float) -> None:
        now = self._conditions(t)
        for key, cause in now.items():
            if key not in self._active:
                fault = Fault(key, cause, t)
                self._active[key] = fault
                self._counts[key] = self._counts.get(key, 0) + 1
                latching = key in LATCHING
                if latching and key not in self._latched:
                    self._latched[key] = fault
                    self._events.append(SafetyEvent(t, "fault", key, cause, True))
                elif not latching:
                    kind = "waiting" if key in STARTUP else "fault"
                    self._events.append(SafetyEvent(t, kind, key, cause, False))
        for key in [k for k in self._active if k not in now]:
            fault = self._active.pop(key)
            latching = key in LATCHING
            message = (
                f"cause cleared, reset to resume: {fault.cause}"
                if key in self._latched
                else f"resumed after: {fault.cause}"
            )
            self._events.append(SafetyEvent(t, "cleared", key, message, latching))
