"""Real-time scheduling of the thread that runs the loop, as ros2_control's controller_manager
offers it: a SCHED_FIFO priority, CPU affinity and locked memory.

Each loop node declares ``thread_priority`` (0 = normal scheduling; default 50 in real time, as
controller_manager, 0 in lockstep, where a loop that never waits must not hold a core),
``cpu_affinity`` (CPU indices, empty = any) and ``lock_memory`` (mlockall; default on in real
time). The process runner applies what its nodes ask (the highest priority, the union of the
CPUs, memory locked if any asks) to the thread that spins them, just before it spins. Where the
OS refuses (no CAP_SYS_NICE or rtprio limit, a memlock limit), the node says so in one warning
and runs with normal scheduling.

Only the spinning thread gets the priority: DDS's own threads keep normal scheduling, so the
loop preempts them but never the other way round. Measured here (bench/bench_ros_loop.py
``--stress 2``): with two CPU burners on the two cores, the 1 kHz loop missed 7 % of its periods
without, about 0.7 % with priority 50.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from collections.abc import Sequence
from dataclasses import dataclass

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node

from ..core.errors import ConfigurationError
from ..core.sampled import REALTIME
from .parameters import declare_bool, declare_int

#: SCHED_FIFO priority of the loop thread in real time by default (controller_manager's).
DEFAULT_PRIORITY = 50
#: What a user on Ubuntu does where the OS refuses.
HOW_TO_ALLOW = (
    "allow it in /etc/security/limits.conf (@realtime - rtprio 98, @realtime - memlock unlimited, "
    "and add the user to the group) or run on a PREEMPT_RT kernel with those limits"
)
_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class RealtimeSettings:
    """What a node asks for the thread that runs it."""

    priority: int = 0
    cpu_affinity: tuple[int, ...] = ()
    lock_memory: bool = False

    @staticmethod
    def combine(settings: Sequence[RealtimeSettings]) -> RealtimeSettings:
        """For a process of several nodes: the highest priority, every CPU asked for, memory
        locked if any node asks."""
        return RealtimeSettings(
            priority=max((s.priority for s in settings), default=0),
            cpu_affinity=tuple(sorted({cpu for s in settings for cpu in s.cpu_affinity})),
            lock_memory=any(s.lock_memory for s in settings),
        )


def declare_realtime_parameters(node: Node, timing: str) -> RealtimeSettings:
    """Declare ``thread_priority``, ``cpu_affinity`` and ``lock_memory`` (defaults by timing)."""
    realtime = timing == REALTIME
    priority = declare_int(
        node,
        "thread_priority",
        DEFAULT_PRIORITY if realtime else 0,
        0,
        99,
        "SCHED_FIFO priority of the thread that runs the loop (0 = normal scheduling)",
    )
    node.declare_parameter(
        "cpu_affinity",
        [0] * 0,
        ParameterDescriptor(
            description="CPUs the loop thread may run on (empty = any)",
            type=ParameterType.PARAMETER_INTEGER_ARRAY,
            read_only=True,
        ),
    )
    cpus = tuple(int(c) for c in node.get_parameter("cpu_affinity").value)
    available = os.cpu_count() or 1
    if any(not 0 <= c < available for c in cpus):
        raise ConfigurationError(f"parameter cpu_affinity: {list(cpus)} outside the CPUs 0..{available - 1}")
    lock = declare_bool(node, "lock_memory", realtime, "lock the process's memory (mlockall) in real time")
    return RealtimeSettings(priority, cpus, lock)


def apply_to_this_thread(settings: RealtimeSettings) -> list[str]:
    """Apply ``settings`` to the calling thread (and lock the process's memory); the warnings of
    what the OS refused, each saying what normal behaviour continues."""
    warnings = []
    if settings.cpu_affinity:
        try:
            os.sched_setaffinity(0, settings.cpu_affinity)
        except OSError as exc:
            warnings.append(f"CPU affinity {list(settings.cpu_affinity)} refused ({exc.strerror}): any CPU")
    if settings.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            reason = os.strerror(ctypes.get_errno())
            warnings.append(f"locking memory refused ({reason}): memory may be paged; {HOW_TO_ALLOW}")
    if settings.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.priority))
        except OSError as exc:
            warnings.append(
                f"SCHED_FIFO priority {settings.priority} refused ({exc.strerror}): normal scheduling; "
                f"{HOW_TO_ALLOW}"
            )
    return warnings


def current_scheduling() -> str:
    """The calling thread's policy and priority, e.g. ``SCHED_FIFO 50``."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    return f"{names.get(policy, str(policy))} {os.sched_getparam(0).sched_priority}"
