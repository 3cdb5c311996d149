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
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ..core.plant import SLFM_JOINTS, SLFM_STATE_NAMES, default_output_joint
from ..core.safety import SafetyLayer, SafetyLimits
from ..core.sampled import LockstepInputs, PeriodClock, SampledPlant, period_ns, stamp_seconds
from ..core.sensor import Sensor
from ..core.uncertainty import perturbed_plant
from .command_source import CommandGate
from .diagnostics import (
    ERROR,
    OK,
    WARN,
    Diagnostics,
    LatencyHistogram,
    SampleStats,
    ThrottledLog,
    create_report_timer,
)
from .messages import JointReader, JointStateMessage, encode_clock, steady_clock
from .parameters import (
    LOCKSTEP,
    declare_bool,
    declare_float,
    declare_int,
    declare_loop_parameters,
    declare_string,
)
from .qos import loop_subscription_qos
from .realtime import declare_realtime_parameters
from .recorded import RecordedPublisher, published_counts
from .runner import run_node


class PlantSimulator(Node):
    """Simulated plant node; the physics is :class:`~egeso_smc_ros.core.sampled.SampledPlant`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(kwargs.pop("node_name", "plant_simulator"), **kwargs)
        self.scenario, _, self.timing, self.dt = declare_loop_parameters(self)
        self.realtime = declare_realtime_parameters(self, self.timing)  # applied by the runner
        self.perturbation = declare_string(
            self,
            "plant_perturbation",
            "",
            "simulate this fixed off-nominal plant instead of the scenario's (YAML in the form of a "
            "scenario's uncertainty: with fixed values, e.g. {constants: {Km: 0.0088, Ks: 1.49}}); "
            "the observer and controller keep their design on the scenario's plant",
        )
        plant = perturbed_plant(self.scenario.plant, self.perturbation, self.scenario.step)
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
        substeps = declare_int(self, "plant_substeps", 1, 1, 1000, "RK4 steps per sample")
        self.output_joint = declare_string(
            self, "output_joint", default_output_joint(plant.state_names), "joint name of y"
        )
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
        self.required_recorders = declare_int(
            self,
            "required_recorders",
            0,
            0,
            100,
            "lockstep: also wait for this many ground_truth subscribers (recorders)",
        )
        self.exit_when_finished = declare_bool(
            self,
            "exit_when_finished",
            False,
            "stop the process once the run of `duration` is complete (what a launch with a duration expects)",
        )
        self.is_slfm = plant.state_names == SLFM_STATE_NAMES
        self.sensor = Sensor(
            counts_per_rev=declare_int(
                self,
                "encoder_counts_per_rev",
                0,
                0,
                10**9,
                "quantize y like an encoder of this many counts (0 = exact)",
            ),
            alpha_noise_std=declare_float(
                self,
                "alpha_noise_std",
                0.0,
                0.0,
                10.0,
                "std of the noise on alpha in joint_states [rad]",
                True,
            ),
            delay_samples=declare_int(
                self, "measurement_delay_samples", 0, 0, 1000, "y in the measurement is this many samples old"
            ),
            seed=declare_int(self, "noise_seed", 0, 0, 2**31 - 1, "seed of the measurement noise"),
        )
        self.measured_ns: int | None = None  # the sample the sensors last read (a re-send reuses it)
        self.measured = (0.0, 0.0, 0.0)  # y, theta, alpha as the sensors read them
        self.sim = SampledPlant(plant, self.scenario.x0, substeps)
        qos = loop_subscription_qos(self.timing == LOCKSTEP)
        self.pub_measurement = RecordedPublisher(self, JointState, "measurement")
        self.pub_joint_states = RecordedPublisher(self, JointState, "joint_states")
        self.pub_truth = RecordedPublisher(self, JointState, "ground_truth")
        self.diagnostics = Diagnostics(self, "plant_simulator", self.timing, "simulation")
        names = plant.state_names
        self.msg_measurement = JointStateMessage((self.output_joint,))
        self.msg_truth = JointStateMessage((*names, "d", "w", "u_prev"))
        self.msg_joint_states = JointStateMessage(SLFM_JOINTS if self.is_slfm else names)
        self.command_reader = JointReader((self.input_joint,))
        self.disturbance_reader = JointReader(("w",))
        lockstep = self.timing == LOCKSTEP
        self.pub_clock = RecordedPublisher(self, ClockMsg, "/clock") if lockstep else None
        self.recorded_publishers = [self.pub_measurement, self.pub_joint_states, self.pub_truth]
        if self.pub_clock is not None:
            self.recorded_publishers.append(self.pub_clock)
        # Raw: the bytes are decoded here (messages.py says why).
        single_source = declare_bool(
            self,
            "single_command_source",
            True,
            "accept command from one publisher only, the first seen (told by its GID); the others' "
            "commands are refused, logged and counted on /diagnostics",
        )
        # A restarted controller takes over once the source is gone: silent for a command
        # timeout (lockstep: the lockstep timeout) or out of the graph.
        silence = self.lockstep_timeout if self.timing == LOCKSTEP else self.command_timeout
        self.command_gate = (
            CommandGate(
                self, JointState, "command", self.on_command, qos, self.publish_diagnostics, silence, True
            )
            if single_source
            else None
        )
        if self.command_gate is None:
            self.create_subscription(JointState, "command", self.on_command, qos, raw=True)
        self.create_subscription(JointState, "disturbance", self.on_disturbance, qos, raw=True)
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
        self.inputs = LockstepInputs(self.use_disturbance)  # what a lockstep sample waits for
        self.period_clock = PeriodClock(self.dt)  # real time
        self.sample_wall = 0.0  # wall time the current sample was published
        # Real time: wall time each recent sample was published, for the latency of its answer.
        self.published_wall: dict[int, float] = {}
        self.sample_ns = 0
        self.start_ns = 0
        self.started = False
        self.finished = False
        self.timeouts = 0
        self.saturated = False
        self.latency = LatencyHistogram()
        self.faults: list[str] = []
        self.run_start = self.run_end = float("nan")  # perf_counter at the first and last sample
        self.stats = SampleStats()  # one entry per step: rate and RK4 time
        # The process runner replaces it: ends the process's spin (exit_when_finished).
        self.request_process_stop: Callable[[], None] = lambda: None
        steady = steady_clock()
        create_report_timer(self, self.publish_diagnostics)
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
        the loop's critical path). Every topic is published whether anyone listens yet or not:
        its history is what a recorder that matches late gets (nodes/qos.py)."""
        ns = self.sample_stamp_ns()
        self.sample_ns = ns
        self.inputs.expect(ns)
        x = self.sim.x.tolist()
        if ns != self.measured_ns:  # the sensors read each sample once
            self.measured_ns = ns
            theta = self.sensor.quantize(x[0]) if self.is_slfm else 0.0
            alpha = self.sensor.alpha(x[1]) if self.is_slfm else 0.0
            self.measured = (self.sensor.measure(self.sim.output()), theta, alpha)
        y_measured, theta, alpha = self.measured
        self.sample_wall = time.perf_counter()
        if self.timing != LOCKSTEP:
            self.published_wall[ns] = self.sample_wall
            if len(self.published_wall) > 64:
                del self.published_wall[next(iter(self.published_wall))]
        u = self.u_applied
        self.pub_measurement.publish(self.msg_measurement.encode(ns, (y_measured,), effort=(u,)))
        if self.pub_clock is not None:
            self.pub_clock.publish(encode_clock(ns))
        truth = (*x, self.sim.disturbance(self.w), self.w, u)
        self.pub_truth.publish(self.msg_truth.encode(ns, truth))
        if self.is_slfm:
            # As the encoder and the strain gauge read them (the velocities are the true ones).
            self.pub_joint_states.publish(self.msg_joint_states.encode(ns, (theta, alpha), x[2:4]))
        else:
            self.pub_joint_states.publish(self.msg_joint_states.encode(ns, x))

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
    def on_command(self, data: bytes) -> None:
        try:
            msg = self.command_reader.decode(data)
            u = self.command_reader.read_one(msg, "effort")
        except ValueError as exc:
            self.log.warn("command", f"command: dropped ({exc})")
            return
        if self.finished:
            return
        now = time.perf_counter()
        answered = msg.stamp_ns
        if self.timing == LOCKSTEP:
            if not self.started or not self.inputs.offer_command(answered, u):
                return  # a duplicate or a stale answer
            self.latency.add(now - self.sample_wall)
            self.try_lockstep_step()
        else:
            # Latency: from publishing the measurement to the command answering it, here.
            published = self.published_wall.pop(answered, None)
            if published is not None:
                self.latency.add(now - published)
            self.safety.on_command(now, u)

    def on_disturbance(self, data: bytes) -> None:
        try:
            msg = self.disturbance_reader.decode(data)
            w = self.disturbance_reader.read_one(msg, "position")
        except ValueError as exc:
            self.log.warn("disturbance", f"disturbance: dropped ({exc})")
            return
        if self.timing == LOCKSTEP:
            if self.inputs.offer_disturbance(msg.stamp_ns, w):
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
        taken = self.inputs.take()
        if taken is None:
            return
        u, w = taken
        if w is not None:
            self.w = w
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
            self.start_run()
            self.publish_sample()
            return
        if self.command_gate is not None:
            self.command_gate.poll()  # a command announced before it could be taken
        waited = time.perf_counter() - self.sample_wall
        if waited > self.lockstep_timeout:
            self.timeouts += 1
            missing = self.inputs.waiting_for() or "nothing"
            self.log.warn(
                "lockstep",
                f"lockstep: no {missing} for sample t = {self.sample_ns * 1e-9:.3f} s "
                f"after {waited:.2f} s (is the controller running?); re-sending the sample",
            )
            self.publish_sample()

    def start_run(self) -> None:
        self.started = True
        self.run_start = time.perf_counter()
        self.get_logger().info("peers found, starting the run")
        self.publish_diagnostics()  # at once: a monitor times the run from here

    def finish(self) -> None:
        self.finished = True
        self.run_end = time.perf_counter()
        self.get_logger().info(f"run complete: {self.k} steps")
        self.publish_diagnostics()
        if self.exit_when_finished:
            self.request_process_stop()

    # ------------------------------------------------------------ real time
    def realtime_tick(self) -> None:
        now = time.perf_counter()
        if not self.started:
            if self.wait_for_peers and not self.peers_ready():
                return
            self.start_ns = self.get_clock().now().nanoseconds
            self.start_run()
            self.period_clock.start(now)
            self.publish_sample()
            return
        # The physics never waits: periods without a tick are integrated all the same (with the
        # held command) and counted as missed.
        periods = 0 if self.finished else self.period_clock.periods(now)
        if periods and self.command_gate is not None:
            self.command_gate.poll()  # a command announced before it could be taken
        if periods == 0:
            return  # done, or an early wake-up
        # No command for command_timeout: the safety layer holds 0 V (said once in the log).
        u = self.safety.output(now)
        if self.commanded and not self.safety.command_fresh(now):
            self.timeouts += 1
        fault = self.log_safety_events()
        for _ in range(periods):
            if self.end_reached():
                self.finish()
                return
            self.advance(u)
            if self.finished:
                return
        self.publish_sample()
        if fault:
            self.publish_diagnostics()  # after the step: the report shows the voltage now held

    def destroy_node(self) -> None:
        if self.command_gate is not None:
            self.command_gate.destroy()  # it holds the node: before the node goes
        super().destroy_node()

    # ------------------------------------------------------------ diagnostics
    def log_safety_events(self) -> bool:
        """Log each safety event once; True for a new fault (to go to /diagnostics at once, so
        that a bag holds it where it happened, not up to a second later)."""
        fault = False
        for event in self.safety.drain_events():
            if event.kind == "fault":
                self.get_logger().warning(event.message)
                fault = True
            else:
                self.get_logger().info(event.message)
        return fault

    @property
    def commanded(self) -> bool:
        """Whether a command has come: before it, holding 0 V is start-up, not a timeout."""
        return self.safety.last_command_time is not None

    def publish_diagnostics(self) -> None:
        realtime = self.timing != LOCKSTEP and self.started
        holding_zero = realtime and self.commanded and not self.safety.command_fresh(time.perf_counter())
        level = ERROR if self.faults else WARN if holding_zero else OK
        if self.faults:
            message = "; ".join(self.faults)
        elif holding_zero:
            message = "command timeout: holding 0 V"
        elif realtime and not self.commanded:
            message = "running: no command yet, holding 0 V"
        else:
            message = "finished" if self.finished else "running"
        alarm = self.command_gate.alarm() if self.command_gate is not None else None
        if alarm is not None:
            level, message = ERROR, f"{alarm}; {message}"
        values = {
            "scenario": self.scenario.name,
            "plant_perturbation": self.perturbation,
            "timing": self.timing,
            "rate_hz": self.stats.report()["rate_hz"],
            "steps": self.k,
            "sim_time_s": self.k * self.dt,
            "missed_periods": self.period_clock.missed,
            **published_counts(*self.recorded_publishers),
            "command_timeouts": self.timeouts,
            "latency_p50_s": self.latency.percentile(50),
            "latency_p99_s": self.latency.percentile(99),
            "latency_max_s": self.latency.max(),
            "saturation_active": self.saturated,
            "applied_voltage_V": self.u_applied,
            "started": self.started,
            "finished": self.finished,
            "run_wall_s": (self.run_end if self.finished else time.perf_counter()) - self.run_start,
            **(self.command_gate.values() if self.command_gate is not None else {}),
        }
        self.diagnostics.publish(level, message, values, self.sample_ns)


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimulator, args)


if __name__ == "__main__":
    raise SystemExit(main())
