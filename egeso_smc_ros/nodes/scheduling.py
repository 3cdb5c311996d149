"""Real-time scheduling of the calling thread: SCHED_FIFO priority, CPU affinity, locked memory.

The operating-system part of :mod:`.realtime`, standard library only (so that it can be checked
as an unprivileged user without the ROS environment).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from collections.abc import Sequence
from dataclasses import dataclass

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
        refused = set_thread_priority(0, settings.priority)  # 0: the calling thread
        if refused:
            warnings.append(
                f"SCHED_FIFO priority {settings.priority} refused ({refused}): normal scheduling; "
                f"{HOW_TO_ALLOW}"
            )
    return warnings


def process_threads() -> set[int]:
    """The thread ids (TIDs) of this process."""
    try:
        return {int(tid) for tid in os.listdir("/proc/self/task")}
    except OSError:  # no procfs
        return set()


def thread_name(tid: int) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm") as f:
            return f.read().strip()
    except OSError:
        return ""


def set_thread_priority(tid: int, priority: int) -> str | None:
    """SCHED_FIFO ``priority`` for thread ``tid`` of this process (0: the calling thread); the
    OS's reason if refused."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def current_scheduling() -> str:
    """The calling thread's policy and priority, e.g. ``SCHED_FIFO 50``."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    return f"{names.get(policy, str(policy))} {os.sched_getparam(0).sched_priority}"
