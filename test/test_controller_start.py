"""When the controller advertises its command: at once in lockstep, with its first set point in
real time (so that a simulator, which starts its run once it sees a command publisher, starts
only when the loop can close). Truth: the ROS graph as another node sees it."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

TIMEOUT = 20.0


def spin_until(executor: object, condition: object, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT
    while not condition():  # type: ignore[operator]
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        executor.spin_once(timeout_sec=0.05)  # type: ignore[attr-defined]


@pytest.mark.ros
@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_the_command_is_advertised_once_the_controller_can_answer(ros_domain: int, timing: str) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from egeso_smc_ros.nodes.controller import ControllerNode
    from egeso_smc_ros.nodes.qos import loop_qos

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    try:
        overrides = [Parameter("timing", value=timing), Parameter("thread_priority", value=0)]
        namespace = f"/advertise_{timing}"  # the other case's endpoints may linger in the graph
        controller = ControllerNode(context=context, namespace=namespace, parameter_overrides=overrides)
        probe = rclpy.create_node("advertise_probe", context=context, namespace=namespace)
        executor.add_node(controller)
        executor.add_node(probe)
        publisher = probe.create_publisher(JointState, "setpoint", loop_qos(True))
        spin_until(
            executor,
            lambda: publisher.get_subscription_count() >= 1,
            "the controller's set point subscription",
        )
        for _ in range(20):  # the graph settles: nothing else is going to be advertised
            executor.spin_once(timeout_sec=0.01)
        before = probe.count_publishers("command")
        assert before == (1 if timing == "lockstep" else 0), before
        msg = JointState(name=["servo"], position=[0.523])
        msg.header.stamp = probe.get_clock().now().to_msg()
        publisher.publish(msg)
        spin_until(executor, lambda: probe.count_publishers("command") == 1, "the command publisher")
    finally:
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
