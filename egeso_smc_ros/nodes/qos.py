"""QoS of the loop topics, in one place.

Lockstep is reliable (no sample may be lost: the simulator waits for each command); real time is
best effort (a late sample is worth less than a fresh one). Publishers of topics a recorder must
get completely keep a deep, transient-local history so that neither a late nor a lagging
recorder loses a sample, while the loop's own best-effort subscriptions are served as they ask.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: How far (in samples) a recorder may lag behind the loop without losing a message.
RECORDER_LAG = 10_000


def loop_qos(reliable: bool, depth: int = 10, keep_for_late_joiners: bool = False) -> QoSProfile:
    """QoS of the loop topics: reliable in lockstep, best effort in real time.

    ``keep_for_late_joiners`` (transient local) lets a subscriber whose match completes a few
    samples late, as discovery allows, still receive them; volatile subscribers are unaffected.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if keep_for_late_joiners else DurabilityPolicy.VOLATILE,
    )


def loop_subscription_qos(lockstep: bool) -> QoSProfile:
    """The loop nodes' subscriptions: reliable and deep in lockstep, best effort and shallow in
    real time (only the newest sample matters)."""
    return loop_qos(lockstep, depth=100 if lockstep else 5)


def recorded_qos() -> QoSProfile:
    """QoS of every *publisher* of a topic a recorder must get completely, in both timings:
    reliable, transient local and a deep history. The loop never waits for it: a keep-last
    writer does not block."""
    return loop_qos(True, depth=RECORDER_LAG, keep_for_late_joiners=True)


DIAGNOSTICS_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: /clock subscriptions (volatile: a node's time source never gets the history, only the newest).
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# The simulator publishes /clock with recorded_qos() like every recorded topic: a recorder that
# matches late gets the history; volatile subscribers (rclpy's time source, CLOCK_QOS) get none.
#: The hardware bridge's e-stop: the last state is kept for a late subscriber and never lost.
ESTOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
