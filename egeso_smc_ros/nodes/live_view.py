"""live_view: the running loop on a Foxglove WebSocket server (the Foxglove app connects to it).

    ros2 run egeso_smc_ros live_view --ros-args -p port:=8765

Serves every loop topic (``topics``: measurement, estimate, command, controller_state,
setpoint, disturbance, joint_states, ground_truth) as the serialized CDR bytes it receives, with
their ``ros2msg`` schemas, and /diagnostics, /tf (the URDF's joints from joint_states, as
robot_state_publisher computes them) and /robot_description (the SRV02 URDF of
:mod:`~egeso_smc_ros.core.robot_description`), at full rate or every ``decimation``-th message.
A message's time is its header stamp: sim time in lockstep, and the server's time follows it.

It never costs the loop: its subscriptions are volatile and keep-last (best effort by default),
so no publisher waits for it; the server queues at most ``message_backlog`` messages for each
viewer and drops a slow viewer's oldest; the server and its viewers run on the SDK's threads,
and a viewer connecting, leaving or sending bad input touches no ROS callback.

The controller's live gains (``controller_node``) appear in Foxglove's parameter panel; a change
goes through that node's own ``set_parameters`` service (:mod:`.live_params`).

foxglove-sdk is imported by this node only, when it starts.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ..core.robot_description import slfm_urdf
from ..core.urdf_kinematics import urdf_joints
from .diagnostics import OK, Diagnostics, ThrottledLog, create_report_timer
from .live_channels import (
    STRING_TYPE,
    TF_TYPE,
    Decimator,
    TfFromJointStates,
    encode_string,
    header_stamp_ns,
    ros2msg_schema,
)
from .live_params import ParameterBridge, ViewerListener
from .messages import steady_clock
from .node_parameters import GAIN_SPECS, LiveViewParameters
from .parameters import LOCKSTEP, declare_parameters
from .qos import DIAGNOSTICS_QOS
from .runner import run_node, spin_until_quiet

JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
#: [s] between two re-sends of the robot description (a viewer subscribing later gets it).
DESCRIPTION_PERIOD = 2.0


class LiveView(Node):
    """Raw, volatile subscriptions into the channels of a Foxglove WebSocket server."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(kwargs.pop("node_name", "live_view"), **kwargs)
        self.params = params = declare_parameters(self, LiveViewParameters)
        self.finish_timeout = params.finish_timeout  # the runner's drain budget
        self.fox = importlib.import_module("foxglove")  # here only: the package runs without it
        self.fox_context = self.fox.Context()
        self.latest_ns = 0
        self.received: dict[str, int] = {}
        self.log = ThrottledLog(self)
        self.qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=params.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE
            if params.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        )
        self.topics = list(dict.fromkeys(self.resolve_topic_name(t) for t in params.topics))
        self.channels = {t: self.channel(t, JOINT_STATE) for t in self.topics}
        self.channels["/diagnostics"] = self.channel("/diagnostics", DIAGNOSTIC_ARRAY)
        self.urdf = slfm_urdf()
        self.description = self.channel(self.resolve_topic_name("robot_description"), STRING_TYPE)
        self.tf_channel = self.channel("/tf", TF_TYPE) if params.tf else None
        self.tf = TfFromJointStates(urdf_joints(self.urdf))
        self.bridge = self.parameter_bridge()
        self.listener = ViewerListener(self.fox, self.bridge)
        self.server = self.start_server()
        self.start_signal = self.resolve_topic_name("ground_truth")
        self.subscriptions_by_topic: dict[str, Any] = {}
        for topic in self.topics:
            if topic != self.start_signal:
                self.subscribe(topic, JointState, self.qos)
        self.subscribe("/diagnostics", DiagnosticArray, DIAGNOSTICS_QOS)
        self.started = time.monotonic()
        self.described_at, self.seen_subscriptions, self.sent_time = -DESCRIPTION_PERIOD, 0, 0
        # Stamped with the latest sample's time (sim time in lockstep), as the loop nodes stamp theirs.
        self.diagnostics = Diagnostics(self, "live_view", LOCKSTEP)
        clock = steady_clock()
        self.create_timer(0.05, self.open_start_signal, clock=clock)
        self.create_timer(0.1, self.housekeeping, clock=clock)
        create_report_timer(self, self.publish_diagnostics)

    # ------------------------------------------------------------ set-up
    def channel(self, topic: str, msgtype: str) -> Any:
        schema = self.fox.Schema(name=msgtype, encoding="ros2msg", data=ros2msg_schema(msgtype))
        return self.fox.Channel(topic, schema=schema, message_encoding="cdr", context=self.fox_context)

    def parameter_bridge(self) -> ParameterBridge | None:
        target = self.params.controller_node
        if not target:
            return None
        if not target.startswith("/"):
            namespace = self.get_namespace().rstrip("/")
            target = f"{namespace}/{target}"
        bridge = ParameterBridge(self, target, tuple(GAIN_SPECS), self.params.parameter_timeout)
        bridge.on_change = self.publish_parameter_values
        return bridge

    def start_server(self) -> Any:
        capabilities = [self.fox.websocket.Capability.Time]
        if self.bridge is not None:
            capabilities.append(self.fox.websocket.Capability.Parameters)
        server = self.fox.start_server(
            name="egeso_smc_ros live view",
            host=self.params.host,
            port=self.params.port,
            capabilities=capabilities,
            server_listener=self.listener,
            context=self.fox_context,
            message_backlog_size=self.params.message_backlog,
        )
        self.listener.server = server
        self.port = server.port
        self.get_logger().info(
            f"live view: serving {len(self.channels) + 2} topics on ws://{self.params.host}:{server.port}"
            f" (decimation {self.params.decimation}, {self.params.reliability})"
        )
        return server

    def subscribe(self, topic: str, msg_type: Any, qos: QoSProfile) -> None:
        self.received[topic] = 0
        callback = self.forwarder(topic, self.channels[topic], topic.endswith("/joint_states"))
        self.subscriptions_by_topic[topic] = self.create_subscription(
            msg_type, topic, callback, qos, raw=True
        )

    def forwarder(self, topic: str, channel: Any, with_tf: bool) -> Callable[[bytes], None]:
        """The callback of ``topic``: count, decimate, log the bytes (and /tf) as they came."""
        keep = Decimator(self.params.decimation)
        log, received = channel.log, self.received
        tf_channel = self.tf_channel if with_tf else None

        def on_message(data: bytes) -> None:
            received[topic] += 1
            if not keep():
                return
            stamp = header_stamp_ns(data)
            if stamp > self.latest_ns:
                self.latest_ns = stamp
            log(data, log_time=stamp)
            if tf_channel is not None and tf_channel.has_sinks():
                try:
                    tf_channel.log(self.tf(data)[1], log_time=stamp)
                except ValueError as exc:
                    self.log.warn("tf", f"{topic}: no /tf ({exc})")

        return on_message

    # ------------------------------------------------------------ timers
    def open_start_signal(self) -> None:
        """Subscribe to ground_truth once every other topic has a publisher (or ``topic_wait``
        passed) and, with ``wait_for_viewer``, a viewer subscribed: a lockstep simulator that
        counts this node in ``required_recorders`` starts then, and no sample goes unseen."""
        if self.start_signal not in self.topics or self.start_signal in self.subscriptions_by_topic:
            return
        others = [s for t, s in self.subscriptions_by_topic.items() if t != "/diagnostics"]
        ready = all(s.get_publisher_count() > 0 for s in others)
        if not ready and time.monotonic() - self.started < self.params.topic_wait:
            return
        if self.params.wait_for_viewer and self.listener.new_subscriptions == 0:
            return
        self.subscribe(self.start_signal, JointState, self.qos)

    def housekeeping(self) -> None:
        """The parameters' first values, the server's time, the robot description."""
        if self.server is None:
            return
        if self.bridge is not None:
            self.bridge.refresh()
        if self.latest_ns != self.sent_time:
            self.sent_time = self.latest_ns
            self.server.broadcast_time(self.latest_ns)
        now, subscriptions = time.monotonic(), self.listener.new_subscriptions
        if subscriptions != self.seen_subscriptions or now - self.described_at >= DESCRIPTION_PERIOD:
            self.seen_subscriptions, self.described_at = subscriptions, now
            if self.description.has_sinks():
                self.description.log(encode_string(self.urdf), log_time=self.latest_ns)

    def publish_parameter_values(self, values: dict[str, Any]) -> None:
        if self.bridge is None or self.server is None:
            return
        name = self.bridge.foxglove_name
        self.server.publish_parameter_values([self.listener.parameter(name(n), v) for n, v in values.items()])

    def publish_diagnostics(self) -> None:
        viewers = len({client for client, _ in set(self.listener.subscribed)})
        values: dict[str, Any] = {"port": self.port, "viewers": viewers}
        values.update({f"received {t}": n for t, n in self.received.items()})
        if self.bridge is not None:
            values["parameters of"] = self.bridge.target
            values["parameters shown"] = ", ".join(sorted(self.bridge.values))
        self.diagnostics.publish(OK, f"serving on port {self.port}", values, self.latest_ns)

    def drain(self, executor: Any) -> None:
        """At the stop: serve what the subscriptions still hold (until 50 ms pass without a
        message, the recorder's rule, or ``finish_timeout``), then close. A viewer of a run that
        ends gets its last samples: the process is stopped with the loop, whose last messages can
        still be on their way to this one (seen on a busy machine: the last 68 ms of a lockstep
        run); the quiet also leaves the server's threads that long to send the last ones."""
        spin_until_quiet(executor, lambda: sum(self.received.values()), self.finish_timeout)
        self.close()

    def close(self) -> None:
        """Stop the server (its viewers are disconnected)."""
        if self.server is not None:
            server, self.server = self.server, None
            self.listener.server = None
            server.stop()


def main(args: list[str] | None = None) -> int:
    return run_node(LiveView, args)


if __name__ == "__main__":
    raise SystemExit(main())
