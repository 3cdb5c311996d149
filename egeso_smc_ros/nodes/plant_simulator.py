"""plant_simulator: the simulated manipulator (or example plant) behind the loop topics.

Publishes the sensor view (``measurement``: y and the voltage applied over the last period), the
true state (``joint_states``, ``ground_truth``) and, in lockstep, ``/clock``. Takes ``command``
(the controller's voltage, stamped with the sample it answers) and ``disturbance`` (w).

Timing:

- ``realtime``: steps on a wall timer at ``rate_hz`` with the last command held; no command for
  ``command_timeout`` -> 0 V, said on /diagnostics.
- ``lockstep``: owns sim time; advances one sample only once the command answering the current
  sample (and w for it) has arrived, so a run is deterministic and as fast as the loop allows.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ..core.plant import SLFM_STATE_NAMES
from ..core.safety import SafetyLayer, SafetyLimits
from ..core.sampled import SampledPlant, period_ns, stamp_seconds
from .common import (
    CLOCK_PUBLISHER_QOS,
    DIAGNOSTICS_QOS,
    ERROR,
    LOCKSTEP,
    OK,
    WARN,
    RecordedPublisher,
    RollingStats,
    SampleStats,
    ThrottledLog,
    declare_bool,
    declare_float,
    declare_loop_parameters,
    declare_output_joint,
    declare_string,
    diagnostic_array,
    diagnostic_stamp,
    joint_state,
    loop_qos,
    ns_stamp,
    published_counts,
    read_joint_state,
    run_node,
    stamp_ns,
    steady_clock,
)

#: Joint names of the SLFM in joint_states: servo = theta, tip = alpha (REP-103 rad, rad/s).
SLFM_JOINTS = ("servo", "tip")


class PlantSimulator(Node):
    """Simulated plant node; the physics is :class:`~egeso_smc_ros.core.sampled.SampledPlant`."""

    def __init__(self) -> None:
        super().__init__("plant_simulator")
        self.scenario, _, self.timing, self.dt = declare_loop_parameters(self)
        plant = self.scenario.plant
        self.saturation = self.scenario.saturation
        self.dt_ns = period_ns(self.dt)
        self.duration = declare_float(
            self,
            "duration",
            0.0,
            0.0,
            1e7,
            "run length [s] (0 = until stopped)",
            read_only=True,
        )
        self.command_timeout = declare_float(
            self, "command_timeout", 0.05, 1e-4, 60.0, "hold 0 V when no command came for this long [s]"
        )
        self.lockstep_timeout = declare_float(
            self,
            "lockstep_timeout",
            1.0,
            0.01,
            600.0,
            "lockstep: warn and re-send a sample after this long [s]",
        )
        substeps = int(
            declare_float(self, "plant_substeps", 1, 1, 1000, "RK4 steps per sample", read_only=True)
        )
        self.output_joint = declare_output_joint(self, plant.state_names, "joint name of y")
        self.input_joint = declare_string(self, "input_joint", "motor", "joint name of the voltage command")
        self.use_disturbance = declare_bool(
            self, "use_disturbance_topic", True, "take the external disturbance w from the disturbance topic"
        )
        self.wait_for_peers = declare_bool(
            self,
            "wait_for_peers",
            True,
            "lockstep: start only once observer, controller and generator are up",
        )
        self.required_recorders = int(
            declare_float(
                self,
                "required_recorders",
                0,
                0,
                100,
                "lockstep: also wait for this many ground_truth subscribers (recorders)",
                read_only=True,
            )
        )
        self.is_slfm = plant.state_names == SLFM_STATE_NAMES
        self.sim = SampledPlant(plant, self.scenario.x0, substeps)
        reliable = self.timing == LOCKSTEP
        qos = loop_qos(reliable, depth=100 if reliable else 5)
        self.pub_measurement = RecordedPublisher(self, JointState, "measurement")
        self.pub_joint_states = RecordedPublisher(self, JointState, "joint_states")
        self.pub_truth = RecordedPublisher(self, JointState, "ground_truth")
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        lockstep = self.timing == LOCKSTEP
        self.pub_clock = (
            RecordedPublisher(self, ClockMsg, "/clock", CLOCK_PUBLISHER_QOS) if lockstep else None
        )
        self.recorded_publishers = [self.pub_measurement, self.pub_joint_states, self.pub_truth]
        if self.pub_clock is not None:
            self.recorded_publishers.append(self.pub_clock)
        self.create_subscription(JointState, "command", self.on_command, qos)
        self.create_subscription(JointState, "disturbance", self.on_disturbance, qos)
        self.log = ThrottledLog(self)
        # The one safety layer (core/safety.py, as in the hardware bridge): the scenario's
        # saturation and, in real time, the command watchdog (lockstep waits for each command).
        self.safety = SafetyLayer(
            SafetyLimits(
                voltage_limit=(self.saturation.lower, self.saturation.upper),
                command_timeout=None if self.timing == LOCKSTEP else self.command_timeout,
            )
        )

        self.k = 0
        self.u_applied = 0.0  # held over the current period
        self.w = 0.0  # held external disturbance
        self.w_by_stamp: dict[int, float] = {}
        self.command_for_sample: float | None = None
        self.sample_wall = 0.0  # wall time the current sample was published
        self.sample_ns = 0
        self.start_ns = 0
        self.started = False
        self.finished = False
        self.missed = 0
        self.timeouts = 0
        self.saturated = False
        self.latency = RollingStats(200_000)
        self.faults: list[str] = []
        self._next_tick = 0.0
        self.stats = SampleStats()  # one entry per step: rate and RK4 time
        steady = steady_clock()
        self.create_timer(1.0, self.publish_diagnostics, clock=steady)
        if self.timing == LOCKSTEP:
            self.create_timer(0.05, self.lockstep_watchdog, clock=steady)
            self.get_logger().info(f"lockstep at dt = {self.dt} s, waiting for peers")
        else:
            self.create_timer(self.dt, self.realtime_tick, clock=steady)
            self.get_logger().info(f"real time at {1.0 / self.dt:.0f} Hz")

    # ------------------------------------------------------------ publishing one sample
    def sample_stamp_ns(self) -> int:
        return self.start_ns + self.k * self.dt_ns

    def publish_sample(self) -> None:
        """The sensor view, clock and true state of sample k (the sensor view first: it is on
        the loop's critical path). Topics nobody listens to are not published (each costs CPU)."""
        ns = self.sample_stamp_ns()
        self.sample_ns = ns
        x = self.sim.x
        self.sample_wall = time.perf_counter()
        self.pub_measurement.publish(
            joint_state(ns, (self.output_joint,), (self.sim.output(),), effort=(self.u_applied,))
        )
        if self.pub_clock is not None:
            self.pub_clock.publish(ClockMsg(clock=ns_stamp(ns)))
        names = self.scenario.plant.state_names
        if self.pub_truth.get_subscription_count():
            truth = (*x, self.sim.disturbance(self.w), self.w, self.u_applied)
            self.pub_truth.publish(joint_state(ns, (*names, "d", "w", "u_prev"), truth))
        if self.pub_joint_states.get_subscription_count():
            if self.is_slfm:
                self.pub_joint_states.publish(joint_state(ns, SLFM_JOINTS, x[:2], x[2:4]))
            else:
                self.pub_joint_states.publish(joint_state(ns, names, x))

    def advance(self, u: float) -> None:
        """Apply u (the safety layer's output: finite, saturated) over one period and move to
        the next sample."""
        self.saturated = self.safety.saturated
        self.u_applied = u
        start = time.perf_counter()
        self.sim.step(self.u_applied, self.w, self.dt)
        self.stats.add(time.perf_counter() - start)
        self.k += 1
        if not np.all(np.isfinite(self.sim.x)):
            self.fault("plant state left the finite range: simulation stopped")

    def fault(self, message: str) -> None:
        if message not in self.faults:
            self.faults.append(message)
            self.get_logger().error(message)
        self.finished = True

    def end_reached(self) -> bool:
        return self.duration > 0 and self.k * self.dt_ns >= round(self.duration * 1e9)

    # ------------------------------------------------------------ inputs
    def _read_command(self, msg: JointState) -> float | None:
        try:
            return float(read_joint_state(msg, (self.input_joint,), "effort")[0])
        except ValueError as exc:
            self.log.warn("command", f"command: dropped ({exc})")
            return None

    def on_command(self, msg: JointState) -> None:
        u = self._read_command(msg)
        if u is None or self.finished:
            return
        now = time.perf_counter()
        answered = stamp_ns(msg.header.stamp)
        if self.timing == LOCKSTEP:
            if not self.started or answered != self.sample_ns or self.command_for_sample is not None:
                return  # a duplicate or a stale answer
            self.latency.add(now - self.sample_wall)
            self.command_for_sample = u
            self.try_lockstep_step()
        else:
            self.latency.add(self.get_clock().now().nanoseconds * 1e-9 - answered * 1e-9)
            self.safety.on_command(now, u)

    def on_disturbance(self, msg: JointState) -> None:
        try:
            w = float(read_joint_state(msg, ("w",), "position")[0])
        except ValueError as exc:
            self.log.warn("disturbance", f"disturbance: dropped ({exc})")
            return
        if self.timing == LOCKSTEP:
            ns = stamp_ns(msg.header.stamp)
            if ns >= self.sample_ns:
                self.w_by_stamp[ns] = w
                self.try_lockstep_step()
        else:
            self.w = w

    # ------------------------------------------------------------ lockstep
    def peers_ready(self) -> bool:
        needed = [
            self.pub_measurement.get_subscription_count() > 0,
            self.count_publishers(self.resolve_topic_name("command")) > 0,
        ]
        needed.append(self.pub_truth.get_subscription_count() >= self.required_recorders)
        if self.use_disturbance:
            needed.append(self.count_publishers(self.resolve_topic_name("disturbance")) > 0)
            needed.append(self.pub_clock is None or self.pub_clock.get_subscription_count() > 0)
        return all(needed)

    def try_lockstep_step(self) -> None:
        if self.command_for_sample is None:
            return
        if self.use_disturbance:
            if self.sample_ns not in self.w_by_stamp:
                return
            self.w = self.w_by_stamp.pop(self.sample_ns)
        u, self.command_for_sample = self.command_for_sample, None
        if self.end_reached():
            self.finish()
            return
        t = stamp_seconds(self.sample_ns)
        self.safety.on_command(t, u)
        self.advance(self.safety.output(t))
        if not self.finished:
            self.publish_sample()

    def lockstep_watchdog(self) -> None:
        if self.finished:
            return
        if not self.started:
            if self.wait_for_peers and not self.peers_ready():
                return
            self.started = True
            self.get_logger().info("peers found, starting the run")
            self.publish_sample()
            return
        waited = time.perf_counter() - self.sample_wall
        if waited > self.lockstep_timeout:
            self.timeouts += 1
            missing = "command" if self.command_for_sample is None else "disturbance w"
            self.log.warn(
                "lockstep",
                f"lockstep: no {missing} for sample t = {self.sample_ns * 1e-9:.3f} s "
                f"after {waited:.2f} s (is the controller running?); re-sending the sample",
            )
            self.publish_sample()

    def finish(self) -> None:
        self.finished = True
        self.get_logger().info(f"run complete: {self.k} steps")
        self.publish_diagnostics()

    # ------------------------------------------------------------ real time
    def realtime_tick(self) -> None:
        now = time.perf_counter()
        if not self.started:
            if self.wait_for_peers and not self.peers_ready():
                return
            self.started = True
            self.get_logger().info("peers found, starting the run")
            self.start_ns = self.get_clock().now().nanoseconds
            self._next_tick = now + self.dt
            self.publish_sample()
            return
        if self.finished or now < self._next_tick - 0.5 * self.dt:
            return  # done, or an early wake-up
        # The physics never waits: periods without a tick are integrated all the same (with the
        # held command) and counted as missed.
        periods = 1 + max(0, int((now - self._next_tick) / self.dt))
        self.missed += periods - 1
        self._next_tick += periods * self.dt
        # No command for command_timeout: the safety layer holds 0 V (said once in the log).
        u = self.safety.output(now)
        if self.k > 0 and not self.safety.command_fresh(now):
            self.timeouts += 1
        self.log_safety_events()
        for _ in range(periods):
            if self.end_reached():
                self.finish()
                return
            self.advance(u)
            if self.finished:
                return
        self.publish_sample()

    # ------------------------------------------------------------ diagnostics
    def log_safety_events(self) -> None:
        for event in self.safety.drain_events():
            if event.kind == "fault":
                self.get_logger().warning(event.message)
            else:
                self.get_logger().info(event.message)

    def publish_diagnostics(self) -> None:
        holding_zero = (
            self.timing != LOCKSTEP and self.k > 0 and not self.safety.command_fresh(time.perf_counter())
        )
        level = ERROR if self.faults else WARN if holding_zero else OK
        message = (
            "; ".join(self.faults)
            if self.faults
            else (
                "command timeout: holding 0 V" if holding_zero else "finished" if self.finished else "running"
            )
        )
        values = {
            "scenario": self.scenario.name,
            "timing": self.timing,
            "rate_hz": self.stats.report()["rate_hz"],
            "steps": self.k,
            "sim_time_s": self.k * self.dt,
            "missed_periods": self.missed,
            **published_counts(*self.recorded_publishers),
            "command_timeouts": self.timeouts,
            "latency_p50_s": self.latency.percentile(50),
            "latency_p99_s": self.latency.percentile(99),
            "latency_max_s": max(self.latency.values) if self.latency.values else float("nan"),
            "saturation_active": self.saturated,
            "applied_voltage_V": self.u_applied,
            "finished": self.finished,
        }
        self.pub_diag.publish(
            diagnostic_array(
                diagnostic_stamp(self, self.timing, self.sample_ns),
                "egeso_smc_ros: plant_simulator",
                level,
                message,
                values,
                "simulation",
            )
        )


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimulator, args)


if __name__ == "__main__":
    raise SystemExit(main())
