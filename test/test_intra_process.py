"""Intra-process delivery (nodes/intra_process.py): rclcpp's rules, checked.

Truth: the rules themselves. Each message published in the process reaches each subscription of
its topic in the process once, in publication order, at most the subscription's depth waiting
(the newest kept); a publisher never waits for a subscription; DDS carries a message only while
a subscription outside the process is matched, and then the outside gets every one of them and
the subscriptions here get them from DDS, once each;
the command gate tells two publishers of the same process apart by their GIDs.

"Outside the process" is, to DDS, another participant: here a second rclpy context in the test
process (its own participant), so the tests need no subprocess.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from egeso_smc_ros.nodes.intra_process import IntraProcessManager, LocalSubscription

pytest.importorskip("rclpy")


# ---------------------------------------------------------------- the manager alone


def drain_all(manager: IntraProcessManager) -> None:
    """Drain until nothing waits: one drain stops after its time slice, and a busy machine can
    take a slice's time between two deliveries (seen with a CPU burner beside the suite)."""
    while manager.pending():
        manager.drain()


def test_each_subscription_gets_every_message_once_in_publication_order() -> None:
    manager = IntraProcessManager()
    got: list[tuple[str, bytes]] = []
    a = LocalSubscription(lambda d: got.append(("a", d)), depth=100)
    b = LocalSubscription(lambda d: got.append(("b", d)), depth=100)
    manager.add("/x", a)
    manager.add("/x", b)
    manager.add("/y", LocalSubscription(lambda d: got.append(("y", d)), depth=100))
    for i in range(5):
        manager.deliver("/x", bytes([i]), b"gid")
        manager.deliver("/y", bytes([10 + i]), b"gid")
    assert got == []  # nothing runs inside publish
    drain_all(manager)
    expected = []
    for i in range(5):
        expected += [("a", bytes([i])), ("b", bytes([i])), ("y", bytes([10 + i]))]
    assert got == expected
    assert not manager.pending()


def test_a_slow_subscription_keeps_its_depth_newest_and_never_blocks_the_publisher() -> None:
    manager = IntraProcessManager()
    got: list[bytes] = []
    manager.add("/x", LocalSubscription(got.append, depth=5))
    for i in range(1000):  # a subscription that has not run for 1000 publications
        manager.deliver("/x", i.to_bytes(2, "little"), b"gid")
    drain_all(manager)
    assert got == [i.to_bytes(2, "little") for i in range(995, 1000)]


def test_deliveries_caused_by_deliveries_run_after_and_the_drain_yields() -> None:
    """A chain (a callback that publishes) runs breadth-first, never inside the publishing
    callback; a chain that never ends (lockstep) leaves the drain after its slice."""
    manager = IntraProcessManager()
    depth: list[int] = []
    running = [0]

    def echo(data: bytes) -> None:
        running[0] += 1
        depth.append(running[0])
        manager.deliver("/x", data, b"gid")  # publishes again, forever
        running[0] -= 1

    manager.add("/x", LocalSubscription(echo, depth=10))
    manager.deliver("/x", b"ping", b"gid")
    start = time.perf_counter()
    manager.drain(slice_s=0.01)
    assert time.perf_counter() - start < 5.0  # it came back (a generous bound: it must not hang)
    assert len(depth) > 1 and set(depth) == {1}  # never re-entered
    assert manager.pending()  # the chain goes on at the next drain


def test_a_gid_subscription_gets_the_publishers_gid() -> None:
    manager = IntraProcessManager()
    got: list[tuple[bytes, bytes]] = []
    manager.add(
        "/c", LocalSubscription(lambda d, g: got.append((d, g)), depth=5, dds_readers=2, wants_gid=True)
    )
    manager.deliver("/c", b"u", b"first")
    manager.deliver("/c", b"v", b"second")
    drain_all(manager)
    assert got == [(b"u", b"first"), (b"v", b"second")]
    assert manager.local_readers("/c") == 2


# ---------------------------------------------------------------- over rclpy, two participants


class Participant:
    """An rclpy context with its nodes and executor (one DDS participant)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, args=[])
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.nodes: list[Any] = []

    def node(self, name: str) -> Any:
        from rclpy.node import Node

        node = Node(name, context=self.ctx, start_parameter_services=False)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def spin(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        self.executor.spin_once(timeout_sec=0.001)
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.001)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def process(ros_domain: int) -> Iterator[Participant]:
    """'This process': a participant whose nodes deliver directly."""
    from egeso_smc_ros.nodes.intra_process import MANAGER

    MANAGER.activate()
    here = Participant()
    try:
        yield here
    finally:
        here.close()
        MANAGER.reset()


def intra_node(here: Participant, name: str) -> Any:
    from egeso_smc_ros.nodes.intra_process import declare_intra_process

    node = here.node(name)
    node.intra_process = declare_intra_process(node)
    assert node.intra_process
    return node


def until(condition: Callable[[], bool], spin: Callable[[], None], what: str, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        spin()


_SERIALIZED: dict[int, bytes] = {}


def joint(i: int) -> bytes:
    """Message i, serialized once (CDR's padding bytes are not set: two serializations of one
    message can differ, so the same bytes are compared)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    if i not in _SERIALIZED:
        _SERIALIZED[i] = serialize_message(JointState(name=["y"], position=[float(i)]))
    return _SERIALIZED[i]


@pytest.mark.ros
def test_dds_only_while_an_outside_subscription_is_matched_and_it_gets_every_message(
    process: Participant,
) -> None:
    from sensor_msgs.msg import JointState

    from egeso_smc_ros.nodes.intra_process import MANAGER, subscribe
    from egeso_smc_ros.nodes.qos import loop_qos, recorded_qos
    from egeso_smc_ros.nodes.recorded import RecordedPublisher

    publisher_node, subscriber_node = intra_node(process, "talker"), intra_node(process, "listener")
    publisher = RecordedPublisher(publisher_node, JointState, "chatter")
    here: list[bytes] = []
    subscribe(subscriber_node, JointState, "chatter", here.append, loop_qos(True, depth=1000))
    for i in range(50):  # nobody outside: nothing on DDS
        publisher.publish(joint(i))
    drain_all(MANAGER)
    assert here == [joint(i) for i in range(50)]
    assert publisher.count == 50 and publisher.sent_on_dds == 0

    outside = Participant()
    try:
        there: list[bytes] = []
        node = outside.node("robot_stack_node")
        node.create_subscription(JointState, "chatter", there.append, recorded_qos(), raw=True)
        until(lambda: publisher.publisher.get_subscription_count() == 2, outside.spin, "the outside match")
        for i in range(50, 150):
            publisher.publish(joint(i))
        drain_all(MANAGER)
        until(lambda: len(there) >= 100, outside.spin, "the outside to get them")
        # Here, the same messages come by DDS now (one way each: never twice).
        until(lambda: len(here) >= 150, process.spin, "the subscription here to get them by DDS")
        process.spin(0.2)  # a duplicate would come within this
        drain_all(MANAGER)
        assert there == [joint(i) for i in range(50, 150)]  # every one, in order
        assert publisher.sent_on_dds == 100
        assert here == [joint(i) for i in range(150)]  # each once, in order
        # What the outside sees of the publisher is what it saw before: its QoS.
        (info,) = node.get_publishers_info_by_topic("/chatter")
        assert info.qos_profile.reliability == recorded_qos().reliability
        assert info.qos_profile.durability == recorded_qos().durability
    finally:
        outside.close()


@pytest.mark.ros
def test_the_command_gate_refuses_a_second_publisher_of_the_same_process(process: Participant) -> None:
    from sensor_msgs.msg import JointState

    from egeso_smc_ros.nodes.command_source import CommandGate
    from egeso_smc_ros.nodes.intra_process import MANAGER
    from egeso_smc_ros.nodes.qos import loop_qos
    from egeso_smc_ros.nodes.recorded import RecordedPublisher

    plant = intra_node(process, "plant")
    accepted: list[bytes] = []
    refusals: list[int] = []
    gate = CommandGate(
        plant,
        JointState,
        "command",
        accepted.append,
        loop_qos(True, depth=100),
        lambda: refusals.append(1),
        1.0,
    )
    first = RecordedPublisher(intra_node(process, "controller"), JointState, "command")
    second = RecordedPublisher(intra_node(process, "controller_2"), JointState, "command")
    try:
        for i in range(20):
            first.publish(joint(i))
            second.publish(joint(1000 + i))
            drain_all(MANAGER)
            process.spin()
        until(lambda: bool(refusals), lambda: (process.spin(0.01), drain_all(MANAGER)), "the refusal report")
        assert accepted == [joint(i) for i in range(20)]  # the first publisher's, every one
        values = gate.values()
        assert values["command_source"] == "/controller"
        assert values["refused_sources"] == "/controller_2"
        assert values["refused_commands"] == 20
        assert first.sent_on_dds == second.sent_on_dds == 0  # it all went directly
    finally:
        gate.destroy()
