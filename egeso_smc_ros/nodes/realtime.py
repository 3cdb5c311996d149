"""Real-time scheduling of the thread that runs the loop, as ros2_control's controller_manager
offers it: a SCHED_FIFO priority, CPU affinity and locked memory.

Each loop node declares ``thread_priority`` (0 = normal scheduling; default 50 in real time, as
controller_manager, 0 in lockstep, where a loop that never waits must not hold a core),
``cpu_affinity`` (CPU indices, empty = any) and ``lock_memory`` (mlockall; default on in real
time). The process runner applies what its nodes ask (the highest priority, the union of the
CPUs, memory locked if any asks) to the thread that spins them, just before it spins. Where the
OS refuses (no CAP_SYS_NICE or rtprio limit, a memlock limit), the node says so in one warning
and runs with normal scheduling.

The spinning thread gets the priority, and so does the EventsExecutor's timer thread (it fires
the timers: left at normal priority, every busy neighbour delayed the simulator's and the
bridge's ticks); DDS's own threads keep normal scheduling, so the loop preempts them but never
the other way round. Measured here (bench/bench_ros_loop.py ``--stress 2``): with two CPU burners
on the two cores, the 1 kHz loop missed 5-18 % of its periods without, 0.55-0.75 % with priority
50 on the loop thread alone, about 0.3 % with the timer thread at 50 too (30 s runs).
"""

from __future__ import annotations

import os

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node

from ..core.errors import ConfigurationError
from ..core.sampled import REALTIME
from .parameters import declare_bool, declare_int
from .scheduling import RealtimeSettings, apply_to_this_thread, current_scheduling

__all__ = ["RealtimeSettings", "apply_to_this_thread", "current_scheduling", "declare_realtime_parameters"]

#: SCHED_FIFO priority of the loop thread in real time by default (controller_manager's).
DEFAULT_PRIORITY = 50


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
