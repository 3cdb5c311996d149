"""fake_driver: a stand-in for the hardware driver behind the hardware bridge, for the tests.

Integrates the SLFM of a scenario with the core's :class:`SampledPlant` (RK4, the voltage held
over each period, no external disturbance: a real plant has no w input) and speaks the
ros2_control conventions the bridge expects: takes the voltage as ``std_msgs/Float64MultiArray``
(forward_command_controller) or ``std_msgs/Float64`` on ``command_topic`` and publishes
``sensor_msgs/JointState`` on ``state_topic`` with raw driver units, to exercise the bridge's
calibration: theta in rad or encoder counts (``raw = sign * theta / scale + offset``, counts
rounded), alpha as strain-gauge volts (``raw = sign * alpha / alpha_gain + offset``) and the
applied voltage as the servo's effort.

Timing:

- ``realtime``: a wall timer at ``rate_hz`` integrates the periods that passed with the last
  voltage held (as a real amplifier holds it) and publishes the state stamped with the clock.
- ``lockstep``: owns sim time like the plant simulator: publishes sample k (and /clock), steps
  once per voltage received, publishes sample k+1; re-sends the sample after 1 s of silence.

Fault injection (parameter ``fault``, settable at run time): ``none``, ``freeze`` (stop
publishing, keep integrating), ``nan`` (publish NaN for theta), ``spike`` (one sample with
theta + 0.5 rad, then ``none`` again). Service ``~/home`` puts the arm back at rest at zero, as an
operator moving it by hand.

Run: ``python test/fake_driver.py --ros-args -p timing:=realtime ...``
"""

from __future__ import annotations

import math
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from egeso_smc_ros.core.sampled import SampledPlant, period_ns
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.nodes.messages import joint_state, ns_stamp, steady_clock
from egeso_smc_ros.nodes.parameters import LOCKSTEP, TIMING_MODES, declare_float, declare_string
from egeso_smc_ros.nodes.qos import CLOCK_QOS, loop_qos
from egeso_smc_ros.nodes.realtime import declare_realtime_parameters
from egeso_smc_ros.nodes.runner import run_node

FAULTS = ("none", "freeze", "nan", "spike")
SPIKE = 0.5  # [rad]


class FakeDriver(Node):
    def __init__(self) -> None:
        super().__init__("fake_driver")
        self.timing = declare_string(self, "timing", "realtime", "realtime or lockstep", TIMING_MODES)
        # As controller_manager runs a real driver's loop: SCHED_FIFO 50 in real time by default.
        self.realtime = declare_realtime_parameters(self, self.timing)
        rate = declare_float(self, "rate_hz", 1000.0, 1.0, 20000.0, "sample rate [Hz]", read_only=True)
        self.dt = 1.0 / rate
        self.dt_ns = period_ns(self.dt)
        scenario = load_scenario(declare_string(self, "scenario", "slfm", "scenario of the plant"))
        self.sim = SampledPlant(scenario.plant, scenario.x0)
        self.joints = (
            declare_string(self, "theta_joint", "servo", "joint of theta"),
            declare_string(self, "alpha_joint", "tip", "joint of alpha"),
        )
        units = declare_string(self, "theta_units", "rad", "rad or counts", ("rad", "counts"))
        cpr = declare_float(self, "theta_counts_per_rev", 4096.0, 1.0, 1e9, "counts per revolution")
        self.counts = units == "counts"
        self.theta_scale = 2.0 * math.pi / cpr if self.counts else 1.0
        self.theta_sign = declare_float(self, "theta_sign", 1.0, -1.0, 1.0, "+1 or -1")
        self.theta_offset = declare_float(self, "theta_offset", 0.0, -1e12, 1e12, "raw reading at 0")
        self.alpha_gain = declare_float(self, "alpha_gain", 1.0, -1e6, 1e6, "rad per raw unit")
        self.alpha_sign = declare_float(self, "alpha_sign", 1.0, -1.0, 1.0, "+1 or -1")
        self.alpha_offset = declare_float(self, "alpha_offset", 0.0, -1e12, 1e12, "raw reading at 0")
        self.fault = declare_string(self, "fault", "none", "injected fault", FAULTS, read_only=False)
        command_topic = declare_string(self, "command_topic", "forward_command_controller/commands", "input")
        command_type = declare_string(
            self, "command_type", "float64_multi_array", "input type", ("float64_multi_array", "float64")
        )
        state_topic = declare_string(self, "state_topic", "driver/joint_states", "output")
        self.add_on_set_parameters_callback(self.on_set_parameters)

        lockstep = self.timing == LOCKSTEP
        qos = loop_qos(True, depth=100)  # a driver publishes reliably (ros2_control's default)
        self.pub_state = self.create_publisher(JointState, state_topic, qos)
        self.pub_clock = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS) if lockstep else None
        msg_type = Float64MultiArray if command_type == "float64_multi_array" else Float64
        self.create_subscription(msg_type, command_topic, self.on_command, loop_qos(lockstep, depth=100))
        self.create_service(Trigger, "~/home", self.on_home)
        self.state_topic, self.command_topic = state_topic, command_topic

        self.u = 0.0
        self.k = 0
        self.start_ns = 0  # real time: the clock at the first sample
        self.commands = 0
        self.started = False
        self.sample_wall = 0.0
        self.next_tick = 0.0
        steady = steady_clock()
        if lockstep:
            self.create_timer(0.05, self.lockstep_watchdog, clock=steady)
        else:
            self.create_timer(self.dt, self.realtime_tick, clock=steady)
        self.get_logger().info(f"fake driver: {self.timing} at {rate:.0f} Hz, theta in {units}")

    # ------------------------------------------------------------ parameters, services
    def on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "fault":
                if p.value not in FAULTS:
                    return SetParametersResult(successful=False, reason=f"fault: one of {FAULTS}")
                self.fault = p.value
                # A frozen driver publishes no more: when its last state went out (the monotonic
                # clock, the same in every process), for a test's bound on the bridge's watchdog.
                last = ""
                if p.value == "freeze":
                    last = f" (last state published at monotonic {self.sample_wall:.6f} s)"
                self.get_logger().info(f"injected fault: {p.value}{last}")
        return SetParametersResult(successful=True)

    def on_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.x = np.zeros_like(self.sim.x)
        response.success, response.message = True, "arm back at rest at zero"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------ the raw view
    def raw(self) -> tuple[float, float]:
        theta, alpha = float(self.sim.x[0]), float(self.sim.x[1])
        if self.fault == "nan":
            theta = math.nan
        elif self.fault == "spike":
            theta += SPIKE
            self.fault = "none"
            self.set_parameters([Parameter("fault", Parameter.Type.STRING, "none")])
        raw_theta = self.theta_sign * theta / self.theta_scale + self.theta_offset
        if self.counts and math.isfinite(raw_theta):
            raw_theta = float(round(raw_theta))
        raw_alpha = self.alpha_sign * alpha / self.alpha_gain + self.alpha_offset
        return raw_theta, raw_alpha

    def publish_state(self, ns: int) -> None:
        if self.fault == "freeze":
            return
        raw_theta, raw_alpha = self.raw()
        self.pub_state.publish(joint_state(ns, self.joints, (raw_theta, raw_alpha), effort=(self.u, 0.0)))
        if self.pub_clock is not None:
            self.pub_clock.publish(ClockMsg(clock=ns_stamp(ns)))
        self.sample_wall = time.monotonic()

    # ------------------------------------------------------------ inputs
    def on_command(self, msg: Float64MultiArray | Float64) -> None:
        data = list(msg.data) if isinstance(msg, Float64MultiArray) else [msg.data]
        if len(data) != 1:
            self.get_logger().error(f"command with {len(data)} values: ignored")
            return
        self.u = float(data[0])  # a driver applies what it gets: the bridge must send only safe values
        self.commands += 1
        if self.timing == LOCKSTEP and self.started:
            self.sim.step(self.u, 0.0, self.dt)
            self.k += 1
            self.publish_state(self.k * self.dt_ns)

    # ------------------------------------------------------------ timing
    def peers_ready(self) -> bool:
        return (
            self.pub_state.get_subscription_count() > 0
            and self.count_publishers(self.resolve_topic_name(self.command_topic)) > 0
            and self.count_subscribers(self.resolve_topic_name("measurement")) > 0
            and self.count_publishers(self.resolve_topic_name("command")) > 0
            and self.count_publishers(self.resolve_topic_name("setpoint")) > 0
            and self.pub_clock is not None
            and self.pub_clock.get_subscription_count() > 0
        )

    def lockstep_watchdog(self) -> None:
        if not self.started:
            if self.peers_ready():
                self.started = True
                self.get_logger().info("peers found, starting the run")
                self.publish_state(0)
            return
        if time.monotonic() - self.sample_wall > 1.0:
            self.get_logger().warning(f"no command for sample {self.k}: re-sending it")
            self.publish_state(self.k * self.dt_ns)

    def realtime_tick(self) -> None:
        now = time.monotonic()
        if not self.started:
            self.started, self.next_tick = True, now + self.dt
            self.start_ns = self.get_clock().now().nanoseconds
            self.publish_state(self.start_ns)
            return
        if now < self.next_tick - 0.5 * self.dt:
            return
        periods = 1 + max(0, int((now - self.next_tick) / self.dt))
        self.next_tick += periods * self.dt
        for _ in range(periods):
            self.sim.step(self.u, 0.0, self.dt)
            self.k += 1
        # Stamped with its physics time, as the simulator does: a late tick integrates whole
        # periods, so the wall clock at publish would tell the observer a gap the plant never had.
        self.publish_state(self.start_ns + self.k * self.dt_ns)


def main(args: list[str] | None = None) -> int:
    return run_node(FakeDriver, args)


if __name__ == "__main__":
    raise SystemExit(main())
