"""The plant simulator's run, one sample at a time, in lockstep or real time: no ROS in here.

:class:`PlantStepper` holds the plant (:class:`~egeso_smc_ros.core.sampled.SampledPlant`), the
simulated sensor, the safety layer (the scenario's saturation and, in real time, the command
watchdog), what a lockstep sample waits for and the real-time period clock. The node
(nodes/plant_simulator.py) turns messages into its calls and publishes what it says.

- Lockstep: sample k (stamp ``start_ns + k dt``) is held until the command answering it and, when
  the disturbance comes from the topic, w for it are in (:meth:`PlantStepper.lockstep_step`);
  then u goes through the safety layer and the plant integrates one period.
- Real time: each tick integrates every period since the last one (:meth:`due_periods`) with the
  latest command held (:meth:`held_voltage`: 0 V once it is older than the command timeout).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable

import numpy as np

from ..core.plant import SLFM_STATE_NAMES, LinearPlant
from ..core.safety import SafetyLayer, SafetyLimits
from ..core.sampled import LockstepInputs, PeriodClock, SampledPlant, period_ns, stamp_seconds
from ..core.sensor import Sensor

#: How many recent real-time samples keep their publish time (for the latency of the answer).
PUBLISHED_KEPT = 64


class Step(enum.Enum):
    """What a step call did, for the node to act on."""

    WAITING = "waiting"  # lockstep: the sample's inputs are not all in yet
    STEPPED = "stepped"  # the plant moved on: publish the new sample
    END = "end"  # the run's duration was reached before this step: finish the run
    STOPPED = "stopped"  # a fault stopped the simulation (reported through ``report_fault``)


class PlantStepper:
    """The simulated plant's state and its stepping rules.

    Parameters
    ----------
    plant, x0, substeps
        The plant simulated, its initial state and the RK4 steps per sample.
    dt
        Sample period [s].
    sensor
        The simulated sensor (quantization, delay, noise on alpha).
    voltage_limit
        (lower, upper) saturation of the applied voltage [V].
    command_timeout
        Real time: 0 V once the last command is older than this [s]; None in lockstep.
    duration
        Run length [s]; 0 = until stopped.
    use_disturbance
        Whether w comes from outside (lockstep then waits for it).
    report_fault
        Called once with each new fault's message (the node logs it).
    on_step_time
        Called with the wall time of each step's integration [s] (the node's statistics).
    """

    def __init__(
        self,
        plant: LinearPlant,
        x0: np.ndarray,
        *,
        dt: float,
        substeps: int = 1,
        sensor: Sensor | None = None,
        voltage_limit: tuple[float, float] = (-math.inf, math.inf),
        command_timeout: float | None = None,
        duration: float = 0.0,
        use_disturbance: bool = True,
        report_fault: Callable[[str], None] = lambda message: None,
        on_step_time: Callable[[float], None] = lambda seconds: None,
    ) -> None:
        self.sim = SampledPlant(plant, x0, substeps)
        self.sensor = sensor or Sensor()
        self.is_slfm = plant.state_names == SLFM_STATE_NAMES
        self.dt, self.dt_ns = dt, period_ns(dt)
        self.duration, self.duration_ns = duration, round(duration * 1e9)
        self.safety = SafetyLayer(SafetyLimits(voltage_limit=voltage_limit, command_timeout=command_timeout))
        self.inputs = LockstepInputs(use_disturbance)  # what a lockstep sample waits for
        self.period_clock = PeriodClock(dt)  # real time
        self.report_fault, self.on_step_time = report_fault, on_step_time
        self.k = 0
        self.start_ns = 0  # stamp of sample 0 (real time: the wall clock at the start)
        self.sample_ns = 0  # stamp of the sample last published
        self.u_applied = 0.0  # held over the current period
        self.w = 0.0  # held external disturbance
        self.saturated = False
        self.finished = False
        self.faults: list[str] = []
        self.timeouts = 0  # real-time ticks with the command timed out, lockstep re-sends
        self.answered_ns: int | None = None  # real time: the sample the latest command answers
        # Real-time ticks at which the answer to the sample before had not come: that period ran
        # with an older command, a delay the core's sampled-data loop does not have.
        self.late_commands = 0
        self._measured_ns: int | None = None  # the sample the sensors last read (a re-send reuses it)
        self._measured = (0.0, 0.0, 0.0)  # y, theta, alpha as the sensors read them
        self._published: dict[int, float] = {}  # real time: stamp -> wall time published

    # ------------------------------------------------------------ one sample
    def sample_stamp_ns(self) -> int:
        """The stamp of sample k."""
        return self.start_ns + self.k * self.dt_ns

    def begin_sample(self) -> int:
        """Sample k is about to be published (again, for a re-send): its stamp."""
        self.sample_ns = self.sample_stamp_ns()
        self.inputs.expect(self.sample_ns)
        return self.sample_ns

    def readings(self) -> tuple[float, float, float]:
        """(y, theta, alpha) of the current sample as the sensors read them, once a sample (a
        re-sent sample gets the same readings); theta and alpha are 0 for a plant not the SLFM."""
        if self.sample_ns != self._measured_ns:
            self._measured_ns = self.sample_ns
            x = self.sim.x
            theta = self.sensor.quantize(float(x[0])) if self.is_slfm else 0.0
            alpha = self.sensor.alpha(float(x[1])) if self.is_slfm else 0.0
            self._measured = (self.sensor.measure(self.sim.output()), theta, alpha)
        return self._measured

    def truth(self) -> tuple[float, ...]:
        """The true state, d, w and the voltage applied over the last period."""
        return (*self.sim.x.tolist(), self.sim.disturbance(self.w), self.w, self.u_applied)

    def advance(self, u: float) -> None:
        """Apply u (the safety layer's output: finite, saturated) over one period and move to
        the next sample."""
        self.saturated = self.safety.saturated
        self.u_applied = u
        start = time.perf_counter()
        self.sim.step(u, self.w, self.dt)
        self.on_step_time(time.perf_counter() - start)
        self.k += 1
        if not all(map(math.isfinite, self.sim.x.tolist())):
            self.fault("plant state left the finite range: simulation stopped")

    def fault(self, message: str) -> None:
        """Stop the simulation; each message reported once."""
        if message not in self.faults:
            self.faults.append(message)
            self.report_fault(message)
        self.finished = True

    def end_reached(self) -> bool:
        """Whether sample k is the run's last (never with duration 0)."""
        return self.duration > 0 and self.k * self.dt_ns >= self.duration_ns

    # ------------------------------------------------------------ lockstep
    def lockstep_step(self) -> Step:
        """Step once the current sample's command (and w) are in."""
        taken = self.inputs.take()
        if taken is None:
            return Step.WAITING
        u, w = taken
        if w is not None:
            self.w = w
        if self.end_reached():
            return Step.END
        t = stamp_seconds(self.sample_ns)
        self.safety.on_command(t, u)
        self.advance(self.safety.output(t))
        return Step.STOPPED if self.finished else Step.STEPPED

    def overdue(self) -> str:
        """Lockstep: the current sample waited too long (counted); what it still lacks."""
        self.timeouts += 1
        return self.inputs.waiting_for() or "nothing"

    # ------------------------------------------------------------ real time
    def start_realtime(self, now: float, start_ns: int) -> None:
        """Sample 0 is stamped ``start_ns``; periods count from the wall time ``now``."""
        self.start_ns = start_ns
        self.period_clock.start(now)

    def due_periods(self, now: float) -> int:
        """Periods a tick at ``now`` covers (0 once finished or for an early wake-up)."""
        return 0 if self.finished else self.period_clock.periods(now)

    @property
    def commanded(self) -> bool:
        """Whether a command has come: before it, holding 0 V is start-up, not a timeout."""
        return self.safety.last_command_time is not None

    def holding_zero(self, now: float) -> bool:
        """A command came, but none for the command timeout: 0 V held."""
        return self.commanded and not self.safety.command_fresh(now)

    def status(self, now: float, realtime: bool) -> tuple[str, str]:
        """("ok" | "warn" | "error", message) of the run for /diagnostics; ``realtime``: a real-time
        run that has started (only there can the command time out)."""
        holding_zero = realtime and self.holding_zero(now)
        if self.faults:
            return "error", "; ".join(self.faults)
        if holding_zero:
            return "warn", "command timeout: holding 0 V"
        if realtime and not self.commanded:
            return "ok", "running: no command yet, holding 0 V"
        return "ok", "finished" if self.finished else "running"

    def on_command(self, now: float, u: float, answered_ns: int) -> None:
        """Real time: a command answering sample ``answered_ns`` came at ``now``."""
        self.safety.on_command(now, u)
        self.answered_ns = answered_ns

    def held_voltage(self, now: float) -> float:
        """The voltage for the periods due at ``now``: the safety layer's output (counted as a
        late command when it does not answer the sample published before them)."""
        u = self.safety.output(now)
        if self.holding_zero(now):
            self.timeouts += 1
        if self.commanded and self.answered_ns != self.sample_ns:
            self.late_commands += 1
        return u

    def run_periods(self, u: float, periods: int) -> Step:
        """Integrate ``periods`` periods with u held (late ticks: the physics never waits)."""
        for done in range(periods):
            if self.end_reached():
                # The run ended within this tick: only the periods up to its end were missed (the
                # clock counted all but one), so published + missed stays the run's samples.
                self.period_clock.missed += done - (periods - 1)
                return Step.END
            self.advance(u)
            if self.finished:
                return Step.STOPPED
        return Step.STEPPED

    def mark_published(self, ns: int, wall: float) -> None:
        """Real time: sample ``ns`` went out at ``wall`` (the recent ones are kept)."""
        self._published[ns] = wall
        if len(self._published) > PUBLISHED_KEPT:
            del self._published[next(iter(self._published))]

    def latency(self, answered_ns: int, now: float) -> float | None:
        """Real time: from publishing sample ``answered_ns`` to its answer at ``now``, once."""
        published = self._published.pop(answered_ns, None)
        return None if published is None else now - published
