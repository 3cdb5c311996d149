"""observer: the extended state observer (EGESO, GESO or linear ESO) as a node.

Sees only what a sensor gives: ``measurement`` (y at sample k and the voltage applied over the
previous period). Publishes ``estimate``: x-hat, d-hat, d-hat', ... and the rate of d-hat,
stamped with the sample it belongs to. The observer design (k_d, poles or gain, start, hold)
comes from the scenario entry of the ``controller`` parameter, so observer and controller agree.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..core.sampled import SampledObserver, period_ns, stamp_seconds
from .common import (
    DIAGNOSTICS_QOS,
    LOCKSTEP,
    OK,
    WARN,
    RecordedPublisher,
    SampleStats,
    ThrottledLog,
    declare_float,
    declare_loop_parameters,
    declare_output_joint,
    diagnostic_array,
    diagnostic_stamp,
    joint_state,
    loop_qos,
    published_counts,
    read_joint_state,
    run_node,
    stamp_ns,
    steady_clock,
)


def estimate_names(state_names: tuple[str, ...], k_d: int) -> tuple[str, ...]:
    """Names in the estimate message: x-hat, then d, d_dot, d_ddot..., then d_rate."""
    derivs = ["d"] + [f"d_{'d' * j}ot" for j in range(1, k_d + 1)]
    return (*(f"{n}_hat" for n in state_names), *(f"{d}_hat" for d in derivs), "d_hat_rate")


class ObserverNode(Node):
    """Runs :class:`~egeso_smc_ros.core.sampled.SampledObserver` on each measurement."""

    def __init__(self) -> None:
        super().__init__("observer")
        self.scenario, self.key, self.timing, self.dt = declare_loop_parameters(self)
        loop = self.scenario.build_loop(self.key)
        plant = self.scenario.plant
        self.output_joint = declare_output_joint(self, plant.state_names, "joint name of y")
        self.innovation_limit = declare_float(
            self,
            "innovation_limit",
            1.0,
            0.0,
            1e9,
            "|y - C x-hat| above this is reported as unhealthy on /diagnostics (0 = off)",
        )
        self.observer = SampledObserver(loop.observer, loop.x_hat0, self.dt)
        self.dt_ns = period_ns(self.dt)
        self.names = estimate_names(plant.state_names, loop.observer.k_d)
        reliable = self.timing == LOCKSTEP
        qos = loop_qos(reliable, depth=100 if reliable else 5)
        self.pub_estimate = RecordedPublisher(self, JointState, "estimate")
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.create_subscription(JointState, "measurement", self.on_measurement, qos)
        self.log = ThrottledLog(self)
        self.last_ns: int | None = None
        self.last_msg: JointState | None = None
        self.innovation = 0.0
        self.stats = SampleStats()
        self.create_timer(1.0, self.publish_diagnostics, clock=steady_clock())
        self.get_logger().info(
            f"{self.key}: k_d = {loop.observer.k_d}, observer poles "
            f"{np.round(np.linalg.eigvals(loop.observer.F), 3).tolist()}"
        )

    def on_measurement(self, msg: JointState) -> None:
        try:
            y = float(read_joint_state(msg, (self.output_joint,), "position")[0])
            u_prev = float(read_joint_state(msg, (self.output_joint,), "effort")[0])
        except ValueError as exc:
            self.log.warn("measurement", f"measurement: dropped ({exc})")
            return
        ns = stamp_ns(msg.header.stamp)
        if self.last_ns is not None and ns <= self.last_ns:
            if ns == self.last_ns and self.last_msg is not None:
                self.pub_estimate.publish(self.last_msg)  # a re-sent sample: answer it again
            return
        start = time.perf_counter()
        gap = (
            None
            if self.last_ns is None or ns - self.last_ns == self.dt_ns
            else stamp_seconds(ns - self.last_ns)
        )
        est = self.observer.update(y, u_prev, elapsed=gap)
        if not (np.all(np.isfinite(est.x_hat)) and np.all(np.isfinite(est.d_hat))):
            self.log.warn("diverged", "observer state is non-finite: not publishing")
            return
        out = joint_state(ns, self.names, (*est.x_hat, *est.d_hat, est.d_hat_rate))
        self.pub_estimate.publish(out)
        self.stats.add(time.perf_counter() - start)
        self.innovation = y - float(self.scenario.plant.C[0] @ est.x_hat)
        self.last_ns, self.last_msg = ns, out

    def publish_diagnostics(self) -> None:
        unhealthy = self.innovation_limit > 0 and abs(self.innovation) > self.innovation_limit
        level = WARN if unhealthy or self.stats.count == 0 else OK
        message = (
            "waiting for measurements"
            if self.stats.count == 0
            else f"innovation {self.innovation:.3g} beyond {self.innovation_limit}"
            if unhealthy
            else "estimating"
        )
        values = {
            "controller": self.key,
            **self.stats.report(),
            "innovation": self.innovation,
            **published_counts(self.pub_estimate),
            "dropped_messages": sum(self.log.counts.values()),
        }
        self.pub_diag.publish(
            diagnostic_array(
                diagnostic_stamp(self, self.timing, self.last_ns),
                "egeso_smc_ros: observer",
                level,
                message,
                values,
            )
        )


def main(args: list[str] | None = None) -> int:
    return run_node(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
