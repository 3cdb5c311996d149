"""recorder: writes topics to a rosbag2 bag (version 9, mcap by default), serialized CDR untouched.

Subscribes raw to each topic of ``topics`` (default: everything the closed loop publishes, plus
/clock, unless ``timing`` is realtime, and /diagnostics) as soon as a publisher appears, with
the type the publishers announce (checked: one type per topic, and its RIHS01 hash equal to that
of the Jazzy definition stored in the bag) and QoS matching what they offer (reliable and
transient local where all offer it, a deep history). Every ``flush_period`` the data goes to
disk as a complete mcap chunk, so a recorder killed with SIGKILL leaves a bag readable up to
then. SIGINT/SIGTERM: takes what the subscriptions still hold, closes the bag (metadata.yaml
written) and exits.

Parameters: ``output`` (bag folder; default ``bags/recorder_<date>_<time>``), ``storage``
(mcap | sqlite3), ``overwrite`` (false: refuse an existing bag), ``topics``, ``flush_period``
(s), and ``scenario``/``controller``/``timing`` (stored in metadata.yaml's custom_data).
"""

from __future__ import annotations

import importlib
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..runs.bag import DEFAULT_TOPICS, BagWriter, rosbags_qos
from .command_source import UNKNOWN_NODE
from .diagnostics import ERROR, OK, Diagnostics, create_report_timer
from .messages import steady_clock
from .node_parameters import RecorderParameters
from .parameters import declare_parameters
from .qos import RECORDER_LAG
from .recorded import RecordedPublisher, Tap, local_publishers
from .runner import run_node, spin_until_quiet

#: [s] between two type checks, each of one recorded topic in turn.
TYPE_CHECK_PERIOD = 0.1
#: [s] after which a topic's publishers are queried whole again though their count is the same.
TYPE_RECHECK_PERIOD = 10.0


def message_class(msgtype: str) -> Any:
    """The Python class of ``pkg/msg/Name``."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class Recorder(Node):
    """Raw subscriptions into a :class:`~egeso_smc_ros.runs.bag.BagWriter`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(kwargs.pop("node_name", "recorder"), **kwargs)
        params = declare_parameters(self, RecorderParameters)
        topics = list(params.topics)
        self.finish_timeout = params.finish_timeout  # the runner's drain budget
        self.intra_process, self.topic_wait = params.intra_process, params.topic_wait
        self.tapped: dict[str, list[tuple[RecordedPublisher, Tap]]] = {}
        metadata = {"scenario": params.scenario, "controller": params.controller, "timing": params.timing}
        path = Path(params.output or f"bags/recorder_{datetime.now():%Y%m%d_%H%M%S}")
        self.writer = BagWriter(path, params.storage, params.overwrite)
        for key, value in metadata.items():
            if value:
                self.writer.set_metadata(key, value)
        if metadata["timing"] == "realtime" and topics == list(DEFAULT_TOPICS):
            topics.remove("/clock")  # real time has no sim time: nothing to wait for
        self.wanted = list(dict.fromkeys(self.resolve_topic_name(t) for t in topics))
        self.start_signal = self.resolve_topic_name("ground_truth")
        self.started_at, self.said_missing = time.monotonic(), False
        self.refused: dict[str, str] = {}
        self.subscribed: set[str] = set()
        self.conflicts: dict[str, str] = {}
        self.diagnostics = Diagnostics(self, "recorder")
        clock = steady_clock()
        self.create_timer(0.1, self.discover, clock=clock)
        # One topic a call: the graph queries of all ten at once took 1-4 ms, on the loop thread
        # when the recorder shares the loop's process (a missed period in real time).
        self.create_timer(TYPE_CHECK_PERIOD, self.check_next_type, clock=clock)
        self._type_checks = 0
        self._type_checked: dict[str, tuple[int, float]] = {}  # topic -> (publishers, when)
        self.create_timer(params.flush_period, self.writer.flush, clock=clock)
        create_report_timer(self, self.publish_diagnostics)
        self.get_logger().info(f"recording {len(self.wanted)} topics into {path}")

    # ------------------------------------------------------------ discovery
    def discover(self, final: bool = False) -> None:
        """Subscribe to each wanted topic once a publisher of it is known; to ground_truth last.

        A lockstep simulator starts once the recorder subscribes to ground_truth
        (``required_recorders``). The loop topics are volatile: a topic whose publisher this
        recorder discovers after the start loses its first samples (seen: a controller discovered
        after a whole 2 s run on a loaded machine, its topics empty in the bag). So ground_truth
        waits for the others, for ``topic_wait`` s at most (a topic nobody publishes), in the
        same pass once they are in; ``final`` (the run is over) waives the wait: a run shorter
        than two passes otherwise left ground_truth out of the bag."""
        others = [t for t in self.wanted if t != self.start_signal]
        for topic in [*others, self.start_signal] if self.start_signal in self.wanted else others:
            if topic in self.subscribed or topic in self.refused:
                continue
            if topic == self.start_signal and not final and not self.others_subscribed():
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self.subscribe(topic, infos)

    def others_subscribed(self) -> bool:
        """Every wanted topic but ground_truth subscribed (or refused), or ``topic_wait`` over."""
        done = self.subscribed | self.refused.keys()
        missing = [t for t in self.wanted if t != self.start_signal and t not in done]
        if not missing:
            return True
        if time.monotonic() - self.started_at < self.topic_wait:
            return False
        if not self.said_missing:
            self.said_missing = True
            self.get_logger().warning(f"no publisher after {self.topic_wait:g} s of: {', '.join(missing)}")
        return True

    def check_next_type(self) -> None:
        """The next subscribed topic in turn (each of the ten default topics once a second):
        :meth:`check_type` if its count of publishers changed, or every ``TYPE_RECHECK_PERIOD``
        s. Counting is a few us; the full query took 0.3-1 ms on the loop's thread."""
        topics = sorted(self.subscribed)
        if not topics:
            return
        topic = topics[self._type_checks % len(topics)]
        self._type_checks += 1
        count, now = self.count_publishers(topic), time.monotonic()
        last = self._type_checked.get(topic)
        if last is None or last[0] != count or now - last[1] >= TYPE_RECHECK_PERIOD:
            self._type_checked[topic] = (count, now)
            self.check_type(topic)

    def check_type(self, topic: str) -> None:
        """A publisher that appears later with another type than the recorded one, or (taken in
        this process) one outside it: said once (its messages cannot be in the bag as recorded)."""
        infos = self.get_publishers_info_by_topic(topic)
        if topic in self.tapped and topic not in self.conflicts:
            ours = {p.node_name for p, _ in self.tapped[topic]}
            others = sorted(
                name
                for i in infos
                if (name := f"{i.node_namespace.rstrip('/')}/{i.node_name}") not in ours
                and UNKNOWN_NODE not in i.node_name
            )
            if others:
                self.conflicts[topic] = (
                    f"taken from this process: {', '.join(others)} not recorded"
                    " (intra_process: false records every publisher)"
                )
                self.get_logger().error(f"{topic}: {self.conflicts[topic]}")
        types = sorted({info.topic_type for info in infos})
        if len(types) > 1 and topic not in self.conflicts:
            recorded = self.writer.topic_types[topic]
            self.conflicts[topic] = f"publishers disagree on the type: {types}; recording {recorded} only"
            self.get_logger().error(f"{topic}: {self.conflicts[topic]}")

    def subscribe(self, topic: str, infos: list[Any]) -> None:
        types = sorted({info.topic_type for info in infos})
        if len(types) != 1:
            return self.refuse(topic, f"publishers disagree on the type: {types}")
        msgtype = types[0]
        if msgtype not in self.writer.typestore.types:
            return self.refuse(topic, f"type {msgtype} is not a Jazzy standard type")
        expected = self.writer.typestore.hash_rihs01(msgtype)
        hashes = {str(info.topic_type_hash) for info in infos} - {"INVALID"}
        if hashes and hashes != {expected}:
            return self.refuse(topic, f"{msgtype} hash {sorted(hashes)} differs from Jazzy's {expected}")
        try:
            msg_class = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            return self.refuse(topic, f"type {msgtype} cannot be imported")
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=RECORDER_LAG,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        offered = [
            rosbags_qos(
                i.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                i.qos_profile.depth,
            )
            for i in infos
        ]
        local = self.local_source(topic, infos)
        if local is None and self.intra_process and any(UNKNOWN_NODE in i.node_name for i in infos):
            return None  # which node publishes is not known yet: decide at the next look
        self.writer.add_topic(topic, msgtype, offered)
        if local:
            tap = self._tap_of(topic)
            self.tapped[topic] = [(publisher, tap) for publisher in local]
            for publisher in local:
                publisher.attach(tap)
        else:
            self.create_subscription(msg_class, topic, self._writer_of(topic), qos, raw=True)
        self.subscribed.add(topic)
        return None

    def local_source(self, topic: str, infos: list[Any]) -> list[RecordedPublisher] | None:
        """This process's publishers of ``topic`` if every publisher the graph lists is one of
        them (then the recorder takes the bytes from them directly), else None."""
        if not self.intra_process:
            return None
        local = local_publishers(topic)
        names = {p.node_name for p in local}
        listed = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]
        if not local or len(listed) != len(local) or any(n not in names for n in listed):
            return None
        return local

    def refuse(self, topic: str, reason: str) -> None:
        self.refused[topic] = reason
        self.get_logger().error(f"not recording {topic}: {reason}")

    def _tap_of(self, topic: str) -> Tap:
        write = self.writer.write

        def on_message(data: bytes, log_time_ns: int) -> None:
            write(topic, log_time_ns, data)

        return on_message

    def _writer_of(self, topic: str) -> Any:
        write = self.writer.write

        def on_message(data: bytes) -> None:
            write(topic, time.time_ns(), data)

        return on_message

    # ------------------------------------------------------------ reporting and stopping
    def publish_diagnostics(self) -> None:
        waiting = [t for t in self.wanted if t not in self.subscribed and t not in self.refused]
        # Waiting for a publisher is not a fault: a recorder cannot tell one that comes late
        # from one that never comes, and the loop's nodes report their own faults.
        level = ERROR if self.refused or self.conflicts else OK
        parts = [f"not recording {t}: {r}" for t, r in self.refused.items()]
        parts += [f"{t}: {r}" for t, r in self.conflicts.items()]
        if waiting:
            parts.append(f"waiting for publishers of {', '.join(waiting)}")
        values: dict[str, Any] = {"bag": str(self.writer.path), "storage": self.writer.storage}
        values.update({f"recorded {t}": n for t, n in self.writer.counts.items()})
        values["taken in this process"] = ", ".join(sorted(self.tapped))  # intra_process
        self.diagnostics.publish(level, "; ".join(parts) or "recording", values)

    def drain(self, executor: Executor) -> None:
        """Take what the subscriptions still hold (until 50 ms pass without a message, or
        ``finish_timeout``), then close the bag."""
        deadline = time.monotonic() + self.finish_timeout
        self.discover(final=True)  # a topic still unsubscribed: its publisher's history, if there
        spin_until_quiet(executor, lambda: self.writer.total, max(0.0, deadline - time.monotonic()))
        self.close()

    def close(self) -> None:
        for taps in self.tapped.values():
            for publisher, tap in taps:
                publisher.detach(tap)
        if not self.writer.closed:
            self.writer.close()
            counts = ", ".join(f"{t} {n}" for t, n in self.writer.counts.items())
            here = f"; taken in this process: {', '.join(sorted(self.tapped))}" if self.tapped else ""
            self.get_logger().info(f"closed {self.writer.path}: {counts}{here}")


def main(args: list[str] | None = None) -> int:
    return run_node(Recorder, args)


if __name__ == "__main__":
    raise SystemExit(main())
