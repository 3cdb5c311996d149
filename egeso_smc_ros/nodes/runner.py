"""Running nodes in a process: one node (``ros2 run``) or several composed on one executor.

Every process of the package spins on rclpy's ``EventsExecutor`` (measured here several times
cheaper per delivery than the SingleThreadedExecutor; see bench/bench_ros_loop.py), in a loop of
``spin_once`` with a short timeout that checks for a stop request: ``spin()`` was seen to ignore
SIGTERM in a child process with these wheels. Start-up and shutdown follow what rclpy expects:
init, create the nodes, spin; on SIGINT/SIGTERM stop spinning, let each node finish (the
recorder takes what its subscriptions still hold and closes its bag), wait briefly for reliable
publishers to be acknowledged, destroy the nodes, ``try_shutdown``.

A configuration or design error, or a parameter value rclpy refuses, stops the process with one
line naming the culprit and exit status 2 (no output was ever sent, so the actuator stays at its
safe 0 V). A process always exits within its teardown budget of a signal, even if DDS teardown
hangs: a thread woken by the signal itself keeps the budget, and a POSIX timer armed at the stop
ends the process from C shortly after, should the hang hold the GIL (:mod:`.exit_timer`).
"""

from __future__ import annotations

import dataclasses
import gc
import io
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
import rclpy.logging
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from ..core.errors import ConfigurationError, DesignError
from ..runs.discovery import keep_discovery_local
from .exit_timer import arm_exit_timer
from .intra_process import MANAGER as INTRA_PROCESS
from .intra_process import IntraProcessManager
from .scheduling import (
    RealtimeSettings,
    apply_to_this_thread,
    cpu_wake_latency_now,
    current_scheduling,
    process_threads,
    set_thread_priority,
    thread_name,
)

#: Longest time the spin loop stays in C++: bounds how long a signal can go unnoticed.
WAKE_PERIOD = 0.1
#: Seconds a process may spend stopping after a signal (plus what its nodes' ``finish`` takes).
TEARDOWN_BUDGET = 1.5
#: Seconds, in all, to wait for reliable publishers' last messages to be acknowledged at the end.
ACK_BUDGET = 0.5
#: Seconds after the budget at which the C-level exit timer ends a process whose Python no
#: longer runs (a teardown hung holding the GIL); the Python guard, if it can, says so first.
HARD_EXIT_GRACE = 0.25

NodeFactory = Callable[..., Node]


def loop_executor(context: Any = None) -> Executor:
    """The executor every loop process spins on."""
    try:
        return EventsExecutor(context=context)
    except io.UnsupportedOperation:
        # It enables faulthandler on sys.stderr, which needs a file descriptor; a captured
        # stderr (pytest, an embedding application) has none: use the process's own.
        saved, sys.stderr = sys.stderr, sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved


def spin_until(
    executor: Executor,
    context: Any,
    stopped: Future,
    wake: float = WAKE_PERIOD,
    intra: IntraProcessManager | None = None,
) -> None:
    """Spin until ``stopped`` is done or the context shuts down. The executor's own loop (C++)
    waits for the future, so no Python runs between two events (a loop of ``spin_once`` polling
    a flag cost about 5 us an event, a fifth of a recorded lockstep sample); it returns every
    ``wake`` s, because a signal's Python handler (which completes ``stopped``) runs only when
    this thread is back in Python. A callback's exception comes out of here (the EventsExecutor
    re-raises it); one raised while the context shuts down is moot.

    With ``intra`` (intra-process delivery, :mod:`.intra_process`) the executor is left when a
    delivery is queued (the future waited on is the manager's), the deliveries run here on this
    thread, and while they go on (a lockstep chain does not end by itself) the executor's ready
    events get their turn every :data:`~.intra_process.DRAIN_SLICE` s."""
    while context.ok() and not stopped.done():
        try:
            if intra is None:
                executor.spin_until_future_complete(stopped, timeout_sec=wake)
                continue
            if intra.pending():
                intra.drain()
                if intra.pending():
                    executor.spin_once(timeout_sec=0.0)  # the ready events, then on
                    continue
            executor.spin_until_future_complete(intra.wake_future(), timeout_sec=wake)
        except ExternalShutdownException:
            return
        except Exception:
            if context.ok():
                raise
            return


def spin_until_quiet(
    executor: Executor, taken: Callable[[], int], budget: float, quiet: float = 0.05
) -> None:
    """A draining node's wait at the stop (the recorder's, the live view's): spin until ``quiet``
    s pass without ``taken()`` (its count of messages taken) changing, or ``budget`` s in all."""
    deadline = time.monotonic() + budget
    quiet_since, seen = time.monotonic(), taken()
    while time.monotonic() < deadline and time.monotonic() - quiet_since < quiet:
        executor.spin_once(timeout_sec=0.01)
        if taken() != seen:
            quiet_since, seen = time.monotonic(), taken()


def wait_for_acks(nodes: Sequence[Node], budget: float = ACK_BUDGET) -> None:
    """Give reliable publishers up to ``budget`` s in all to have their last messages
    acknowledged (a recorder in another process gets the final samples)."""
    end = time.monotonic() + budget
    for node in nodes:
        for publisher in list(node.publishers):
            left = end - time.monotonic()
            if left <= 0:
                return
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                try:
                    publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
                except Exception:  # a publisher already gone: nothing to wait for
                    pass


class StopRequest:
    """SIGINT/SIGTERM as a flag the spin loop polls, plus two guards that end the process
    ``budget`` s after the first signal whatever the main thread is doing: a thread woken
    through Python's signal wake-up fd (the C-level handler writes it even while the main thread
    is inside the middleware), and, for a main thread stuck in C holding the GIL (where no
    Python thread runs), a POSIX timer that calls ``_exit`` from C ``HARD_EXIT_GRACE`` s later.
    A second signal exits at once."""

    def __init__(self, budget: float) -> None:
        self.signum: int | None = None
        self.stopped = Future()  # done at the first signal or request: the spin loop waits for it
        self.exit_code = 0
        self.budget = budget
        self._read, write = socket.socketpair()
        write.setblocking(False)
        self._write = write
        self.wakers: list[Callable[[], None]] = []  # what else the spin loop may be waiting on
        signal.set_wakeup_fd(write.fileno(), warn_on_full_buffer=False)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        threading.Thread(target=self._guard, name="teardown_guard", daemon=True).start()

    def __call__(self) -> bool:
        return self.signum is not None

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self.signum is not None:
            _exit(self.exit_code)
        self.signum = signum
        arm_exit_timer(self.budget + HARD_EXIT_GRACE, self.exit_code)
        self._wake_spin()

    def request(self) -> None:
        """Stop from inside (e.g. a finished run): as a signal would, with the same budget."""
        if self.signum is None:
            self.signum = 0
            arm_exit_timer(self.budget + HARD_EXIT_GRACE, self.exit_code)
            try:
                self._write.send(b"\0")
            except OSError:
                pass
        self._wake_spin()

    def _wake_spin(self) -> None:
        if not self.stopped.done():
            self.stopped.set_result(True)
        for wake in self.wakers:
            wake()

    def _guard(self) -> None:
        self._read.recv(1)  # blocks until the first signal (or request)
        time.sleep(self.budget)
        print(
            f"[egeso_smc_ros] stopping took over {self.budget:.1f} s (DDS teardown); exiting", file=sys.stderr
        )
        _exit(self.exit_code)


def run_nodes(
    factories: Sequence[NodeFactory],
    args: list[str] | None = None,
    usage: str = "",
    doc: str = "",
) -> int:
    """Create the nodes of ``factories`` in one process, spin them on one executor until a
    signal (or a node's ``request_process_stop()``), stop them cleanly and exit.

    Every node gets the process's ROS arguments (``--ros-args``: parameter files, ``-p``,
    remaps); node-specific ones take the rcl form ``NODE:name:=value`` / ``-r NODE:__ns:=/ns``,
    so each node runs exactly as when started alone. A node with ``drain(executor)`` (the
    recorder: take what the subscriptions still hold) runs it after the other nodes stopped
    spinning, within its ``finish_timeout``; ``close()`` is always called.
    """
    argv = list(args if args is not None else sys.argv)
    user_args = argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in user_args or "--help" in user_args:
        print(usage or f"usage: {Path(argv[0]).stem} [--ros-args --params-file FILE -p NAME:=VALUE ...]")
        print()
        print(doc.strip())
        return 0
    discovery = keep_discovery_local()  # before rclpy.init, which reads it
    INTRA_PROCESS.activate()  # before the nodes: their publishers and subscriptions join it
    if not _init(argv):
        return _exit(2)
    context = rclpy.get_default_context()
    nodes: list[Node] = []
    stop = StopRequest(TEARDOWN_BUDGET)
    executor: Executor | None = None
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
        if nodes:
            nodes[0].get_logger().info(discovery)
        executor = loop_executor(context)
        _spin(executor, context, nodes, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigurationError, DesignError) as exc:
        print(f"[egeso_smc_ros] {exc}", file=sys.stderr)
        code = 2
    except ParameterException as exc:
        print(f"[egeso_smc_ros] parameter {str(exc).splitlines()[0]}", file=sys.stderr)
        code = 2
    finally:
        stop.exit_code = code
        stop.request()
        _teardown(executor, context, nodes, acknowledge=code == 0)
    return _exit(code)


def _init(argv: list[str]) -> bool:
    """rclpy.init without its signal handlers (ours are :class:`StopRequest`); False after one
    line naming what rcl refused (a malformed argument or parameter file)."""
    # rcl logs its own line for a bad params file; ours names the file once.
    rclpy.logging.set_logger_level("rcl", rclpy.logging.LoggingSeverity.FATAL)
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # RCLError
        print(f"[egeso_smc_ros] cannot start: {str(exc).splitlines()[0]}", file=sys.stderr)
        return False
    rclpy.logging.set_logger_level("rcl", rclpy.logging.LoggingSeverity.UNSET)
    return True


def _spin(executor: Executor, context: Any, nodes: list[Node], stop: StopRequest) -> None:
    """Spin every node until a stop is asked, then let the recorder (``drain``) take what its
    subscriptions still hold, the other nodes no longer spinning."""
    draining = [n for n in nodes if hasattr(n, "drain")]
    stop.budget += sum(float(getattr(n, "finish_timeout", 0.0)) for n in draining)
    for node in nodes:
        executor.add_node(node)
    # What start-up allocated stays alive; out of the collector's sight, a full collection no
    # longer walks it (such a pause was seen to cost a 1 kHz loop several periods).
    gc.freeze()
    before = process_threads()
    settings = _schedule(nodes)  # before any callback runs: locking memory takes ~0.1 s
    if settings.priority > 0:
        executor.spin_once(timeout_sec=0.0)  # the EventsExecutor starts its timer thread here
        _schedule_timer_threads(nodes[0], settings.priority, process_threads() - before)
    if settings.priority > 0 and settings.middleware_priority > 0:  # below a loop thread at FIFO
        _schedule_middleware_threads(nodes[0], min(settings.middleware_priority, settings.priority - 1))

    for node in nodes:
        if hasattr(node, "request_process_stop"):
            node.request_process_stop = stop.request  # e.g. the simulator, when its run is complete
    if not settings.garbage_collection:
        # Its pauses (0.1-5 ms, about nine a second at 1 kHz here) fell at random moments on
        # the loop thread and overlapped missed periods; a started loop frees what it makes by
        # reference counting (no cycles: test/test_reference_cycles.py).
        gc.disable()
    intra = INTRA_PROCESS if any(getattr(n, "intra_process", False) for n in nodes) else None
    if intra is not None:
        stop.wakers.append(intra.wake)
    spin_until(executor, context, stop.stopped, intra=intra)
    gc.enable()
    stop.request()  # the budget runs from here on
    if context.ok() and draining:
        for node in nodes:
            if node not in draining:
                executor.remove_node(node)
        for node in draining:
            node.drain(executor)  # type: ignore[attr-defined]


def _schedule(nodes: list[Node]) -> RealtimeSettings:
    """Real-time scheduling of this (the spinning) thread, as the nodes ask (nodes/realtime.py);
    the settings applied (priority 0 where the OS refused it)."""
    asked = [n.realtime for n in nodes if isinstance(getattr(n, "realtime", None), RealtimeSettings)]
    settings = RealtimeSettings.combine(asked)
    if not nodes or settings == RealtimeSettings():
        return settings
    logger = nodes[0].get_logger()
    warnings = apply_to_this_thread(settings)
    for warning in warnings:
        logger.warning(warning)
    cpus = f", CPUs {list(settings.cpu_affinity)}" if settings.cpu_affinity else ""
    locked = ", memory locked" if settings.lock_memory else ""
    latency = cpu_wake_latency_now() if settings.cpu_wake_latency >= 0 else None
    woken = f", CPU wake-up latency {latency} us" if latency is not None else ""
    collector = "" if settings.garbage_collection else ", garbage collector off"
    logger.info(f"loop thread: {current_scheduling()}{cpus}{locked}{woken}{collector}")
    if settings.priority > 0 and os.sched_getscheduler(0) != os.SCHED_FIFO:  # refused
        return dataclasses.replace(settings, priority=0)
    return settings


def _schedule_timer_threads(node: Node, priority: int, new_threads: set[int]) -> None:
    """The loop thread's priority for the executor's timer thread (``new_threads`` but DDS's):
    the EventsExecutor fires timers from a thread of its own, which at normal priority a busy
    neighbour delays, and the simulator's or the bridge's tick with it."""
    timer_threads = [t for t in sorted(new_threads) if not thread_name(t).startswith("dds.")]
    _raise_threads(node, timer_threads, priority, "the executor's timer thread", "executor timer thread")


def _schedule_middleware_threads(node: Node, priority: int) -> None:
    """SCHED_FIFO ``priority`` for the process's DDS threads (``dds.*``): the loop thread waits
    for them (a writer's lock, held while a joining reader is matched), so a normal process
    must not preempt them (nodes/realtime.py)."""
    threads = [t for t in sorted(process_threads()) if thread_name(t).startswith("dds.")]
    _raise_threads(node, threads, priority, "the DDS threads", f"DDS threads ({len(threads)})")


def _raise_threads(node: Node, threads: list[int], priority: int, refused_what: str, said: str) -> None:
    """SCHED_FIFO ``priority`` for ``threads``: one warning naming ``refused_what`` where the OS
    refuses, else one line ``<said>: SCHED_FIFO <priority>``."""
    refused = [r for r in (set_thread_priority(t, priority) for t in threads) if r]
    if refused:
        node.get_logger().warning(f"SCHED_FIFO {priority} for {refused_what} refused ({refused[0]})")
    elif threads:
        node.get_logger().info(f"{said}: SCHED_FIFO {priority}")


def _teardown(executor: Executor | None, context: Any, nodes: list[Node], acknowledge: bool) -> None:
    """Close (the recorder's bag first), give reliable publishers their acknowledgements,
    destroy the nodes, shut rclpy down: the order rclpy expects."""
    for node in nodes:
        close = getattr(node, "close", None)
        if close is not None:
            close()  # before teardown: the recorder's bag is complete whatever follows
    if acknowledge and context.ok():
        wait_for_acks(nodes)
    if executor is not None:
        executor.shutdown(timeout_sec=0.5)
    for node in nodes:
        node.destroy_node()
    INTRA_PROCESS.reset()
    rclpy.try_shutdown()


def run_node(factory: NodeFactory, args: list[str] | None = None) -> int:
    """``main`` of a single-node executable: :func:`run_nodes` with one node, its module's
    docstring as ``--help``."""
    module = sys.modules.get(getattr(factory, "__module__", ""))
    argv = list(args if args is not None else sys.argv)
    name = Path(argv[0]).stem if argv else "node"  # the executable, or the module file
    usage = f"usage: ros2 run egeso_smc_ros {name} [--ros-args --params-file FILE -p NAME:=VALUE ...]"
    return run_nodes([factory], argv, usage, (module.__doc__ or "") if module else "")


def _exit(code: int) -> int:
    """Exit now: interpreter and DDS teardown otherwise take up to a second more."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
