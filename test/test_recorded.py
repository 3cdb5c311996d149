"""RecordedPublisher hands a recorder in its process the bytes of every message it publishes,
serialized bytes and message objects alike (a bridge that published message objects once left
``measurement`` empty in the bag of a recorder composed beside it). Truth: rclpy's own
serialization of the message, and the order and number of what was published."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")


@pytest.mark.ros
def test_taps_get_the_bytes_of_objects_and_of_bytes_in_order_and_late_taps_the_history(
    ros_domain: int,
) -> None:
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from egeso_smc_ros.nodes.messages import JointStateMessage
    from egeso_smc_ros.nodes.recorded import RecordedPublisher

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    try:
        node = rclpy.create_node("recorded_probe", context=context, namespace="/recorded_probe")
        publisher = RecordedPublisher(node, JointState, "measurement")
        early: list[bytes] = []
        publisher.attach(lambda data, _stamp: early.append(data))
        as_object = JointState(name=["servo"], position=[0.25], effort=[1.5])
        as_bytes = JointStateMessage(("servo",)).encode(7, (0.5,), effort=(2.0,))
        publisher.publish(as_object)
        publisher.publish(as_bytes)
        assert early == [serialize_message(as_object), as_bytes]
        late: list[bytes] = []
        publisher.attach(lambda data, _stamp: late.append(data))  # the history first
        assert late == early and publisher.count == 2
        assert publisher.get_subscription_count() == 2  # the two taps, nobody over DDS
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
