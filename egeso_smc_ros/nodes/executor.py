"""A lean single-node executor for the loop nodes.

rclpy's SingleThreadedExecutor rebuilds its wait set, a timeout timer and a task per callback on
every wake-up: measured here, about 0.7 ms of CPU per loop sample and node, which caps a
four-process lockstep loop near 450 samples/s and makes a 1 kHz real-time loop impossible on
two cores. (rclpy.experimental.EventsExecutor hangs and ignores SIGTERM with these wheels.)
This executor builds the wait set once and runs callbacks directly. It serves what the loop
nodes have: subscriptions, timers, services (parameter services), guard conditions and event
handlers (waitables); entities created later are picked up at the next wake-up.
"""

from __future__ import annotations

from rclpy._rclpy_pybind11 import WaitSet
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition


def _run(coroutine: object) -> None:
    """Run an rclpy ``async def`` callback that never awaits anything pending."""
    try:
        coroutine.send(None)  # type: ignore[attr-defined]
    except StopIteration:
        pass


class LoopExecutor:
    """Spin one node: wait, take what is ready, call it; until the context shuts down."""

    def __init__(self, node: Node, wake_period: float = 0.1) -> None:
        self.node = node
        self.wake_ns = int(wake_period * 1e9)  # bounds how long shutdown can go unnoticed
        self.take_failures: dict[str, int] = {}

    def _prepare(self) -> None:
        node = self.node
        self.context = node.context
        self.sigint = SignalHandlerGuardCondition(self.context)
        self.subs = list(node.subscriptions)
        self.timers = list(node.timers)
        self.services = list(node.services)
        self.guards = [*node.guards, self.sigint]
        self.waitables = list(node.waitables)
        counts = [len(self.subs), len(self.guards), len(self.timers), 0, len(self.services), 0]
        for w in self.waitables:
            n = w.get_num_entities()
            counts = [
                counts[0] + n.num_subscriptions,
                counts[1] + n.num_guard_conditions,
                counts[2] + n.num_timers,
                counts[3] + n.num_clients,
                counts[4] + n.num_services,
                counts[5] + n.num_events,
            ]
        self.wait_set = WaitSet(*counts, self.context.handle)
        self.sub_of = {s.handle.pointer: s for s in self.subs}
        self.timer_of = {t.handle.pointer: t for t in self.timers}
        self.service_of = {s.handle.pointer: s for s in self.services}

    def _entities_changed(self) -> bool:
        node = self.node
        now = (sum(1 for _ in node.subscriptions), sum(1 for _ in node.timers), sum(1 for _ in node.services))
        return now != (len(self.subs), len(self.timers), len(self.services))

    def spin_once(self, timeout: float | None = None) -> int:
        """Wait up to ``timeout`` (default: the wake period), run everything that became ready
        and return how many entities were ready."""
        if not hasattr(self, "wait_set"):
            self._prepare()
        elif self._entities_changed():  # e.g. a subscription created after the first spin
            self.sigint.destroy()
            self._prepare()
        wait_set = self.wait_set
        wait_set.clear_entities()
        for s in self.subs:
            wait_set.add_subscription(s.handle)
        for t in self.timers:
            wait_set.add_timer(t.handle)
        for s in self.services:
            wait_set.add_service(s.handle)
        for g in self.guards:
            wait_set.add_guard_condition(g.handle)
        for w in self.waitables:
            w.add_to_wait_set(wait_set)
        wait_set.wait(self.wake_ns if timeout is None else int(timeout * 1e9))
        if not self.context.ok():
            return 0
        try:
            return self._dispatch(wait_set)
        except (RuntimeError, InvalidHandle):
            if self.context.ok():
                raise
            # A signal shut the context down between wait and take: nothing left to do.
            return 0

    def _dispatch(self, wait_set: WaitSet) -> int:
        ready = 0
        for ptr in wait_set.get_ready_entities("timer"):
            ready += 1
            timer = self.timer_of[ptr]
            timer.handle.call_timer()
            timer.callback()
        for ptr in wait_set.get_ready_entities("subscription"):
            ready += 1
            sub = self.sub_of[ptr]
            try:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except RuntimeError as exc:
                if not self.context.ok():
                    return ready
                self._take_failed(sub.topic_name, exc)
                continue
            if taken is not None:
                sub.callback(taken[0])
        for ptr in wait_set.get_ready_entities("service"):
            srv = self.service_of[ptr]
            request, header = srv.handle.service_take_request(srv.srv_type.Request)
            if header is not None:
                srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        for w in self.waitables:
            if w.is_ready(wait_set):
                ready += 1
                _run(w.execute(w.take_data()))
        return ready

    def _take_failed(self, topic: str, exc: RuntimeError) -> None:
        """A message rclpy could not convert (seen rarely while peers shut down): dropped, said
        once per topic; the node goes on (in lockstep the simulator re-sends the sample)."""
        if topic not in self.take_failures:
            self.node.get_logger().warning(f"{topic}: a message could not be taken, dropped ({exc})")
        self.take_failures[topic] = self.take_failures.get(topic, 0) + 1

    def spin(self) -> None:
        """Spin until the context shuts down (SIGINT, SIGTERM or rclpy.shutdown)."""
        self._prepare()
        try:
            while self.context.ok():
                self.spin_once()
        finally:
            self.sigint.destroy()
