"""Real-time scheduling of the loop thread: what is applied, and a clear warning where the OS
refuses. Truth: the operating system itself (``os.sched_getscheduler`` of the thread, and the
refusal an unprivileged user gets), in subprocesses so that this process keeps its scheduling."""

from __future__ import annotations

import gc
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

from egeso_smc_ros.nodes.realtime import RealtimeSettings
from egeso_smc_ros.nodes.scheduling import CPU_DMA_LATENCY, cpu_wake_latency_now

ROOT = Path(__file__).resolve().parents[1]
SCHEDULING = ROOT / "egeso_smc_ros" / "nodes" / "scheduling.py"
PROBE = (
    "from scheduling import RealtimeSettings, apply_to_this_thread, current_scheduling\n"
    "from scheduling import cpu_wake_latency_now\n"
    "for w in apply_to_this_thread(RealtimeSettings(40, (0,), True, 0.0)): print('WARN', w)\n"
    "print('NOW', current_scheduling(), sorted(__import__('os').sched_getaffinity(0)))\n"
    "print('LATENCY', cpu_wake_latency_now())\n"
)


def run_probe(prefix: list[str]) -> list[str]:
    """The probe in a fresh interpreter on a world-readable copy of the (standard-library only)
    scheduling module, so that an unprivileged user can run it wherever the checkout lies."""
    folder = Path(tempfile.mkdtemp(prefix="egeso_sched_"))
    try:
        shutil.copy(SCHEDULING, folder / "scheduling.py")
        folder.chmod(0o755)
        (folder / "scheduling.py").chmod(0o644)
        python = getattr(sys, "_base_executable", sys.executable)
        run = subprocess.run(
            [*prefix, python, "-c", f"import sys; sys.path.insert(0, {str(folder)!r})\n" + PROBE],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=folder,
        )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    assert run.returncode == 0, run.stderr
    return run.stdout.splitlines()


def test_combine_takes_the_highest_priority_every_cpu_any_lock_and_the_shortest_latency() -> None:
    combined = RealtimeSettings.combine(
        [
            RealtimeSettings(10, (1,), False, 1e-4),
            RealtimeSettings(50, (0, 1), True),
            RealtimeSettings(cpu_wake_latency=2e-5),
        ]
    )
    assert combined == RealtimeSettings(50, (0, 1), True, 2e-5)
    assert combined.garbage_collection  # on: not every node asks it off
    off = RealtimeSettings(garbage_collection=False)
    assert not RealtimeSettings.combine([off, off]).garbage_collection
    assert RealtimeSettings.combine([RealtimeSettings(), RealtimeSettings(5)]).cpu_wake_latency < 0
    assert RealtimeSettings.combine([]) == RealtimeSettings()


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or an rtprio limit here")
def test_priority_affinity_and_lock_are_applied_where_permitted() -> None:
    """Truth for the wake-up latency: the kernel's own PM QoS value, 0 while the probe holds its
    request and back to what it was once the probe has ended (the request dies with it)."""
    # Another real-time run (a test beside this one, on another pytest worker) may hold its own
    # request at 0 for a while: wait until nobody does, and afterwards until its value is back.
    before = _wake_latency_when(lambda now: now != 0)
    if before is None:
        pytest.skip(f"{CPU_DMA_LATENCY} unreadable")
    if before == 0:
        pytest.skip(f"{CPU_DMA_LATENCY} held at 0 by another process for {HELD_ELSEWHERE_WAIT:g} s")
    lines = run_probe([])
    assert lines == ["NOW SCHED_FIFO 40 [0]", "LATENCY 0"], lines
    assert _wake_latency_when(lambda now: now == before) == before


#: [s] the longest wait for other processes' wake-up latency requests to end.
HELD_ELSEWHERE_WAIT = 180.0


def _wake_latency_when(wanted: Any) -> int | None:
    """The kernel's PM QoS CPU wake-up latency [us] once ``wanted(value)`` holds (polled every
    10 ms for at most ``HELD_ELSEWHERE_WAIT`` s; the last value read if it never does)."""
    end = time.monotonic() + HELD_ELSEWHERE_WAIT
    now = cpu_wake_latency_now()
    while now is not None and not wanted(now) and time.monotonic() < end:
        time.sleep(0.01)
        now = cpu_wake_latency_now()
    return now


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("setpriv") is None, reason="needs root to drop to nobody"
)
def test_refusal_is_one_clear_warning_each_and_normal_scheduling() -> None:
    """As an unprivileged user (no CAP_SYS_NICE, rtprio and memlock limits as set): the refused
    steps are named with what continues and what to change; the thread stays SCHED_OTHER."""
    lines = run_probe(["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", "--inh-caps=-all"])
    warnings = [line for line in lines if line.startswith("WARN")]
    assert any(
        "SCHED_FIFO priority 40 refused" in w and "normal scheduling" in w and "limits.conf" in w
        for w in warnings
    ), lines
    assert any(f"CPU wake-up latency 0 us refused ({CPU_DMA_LATENCY}:" in w for w in warnings), lines
    assert lines[-2].startswith("NOW SCHED_OTHER 0"), lines


def thread_policies(pid: int) -> dict[str, list[str]]:
    """Thread name -> the scheduling of each of its threads, e.g. ``SCHED_FIFO 50``, as the OS
    reports them for process ``pid``."""
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    out: dict[str, list[str]] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            comm = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            policy = os.sched_getscheduler(int(tid))
            priority = os.sched_getparam(int(tid)).sched_priority
        except OSError:  # the thread ended meanwhile
            continue
        out.setdefault(comm, []).append(f"{names.get(policy, policy)} {priority}")
    return out


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or an rtprio limit here")
@pytest.mark.parametrize("priority", [50, 0])
def test_the_executor_timer_thread_gets_the_loop_priority(
    ros_domain: int, tmp_path: Path, priority: int
) -> None:
    """A real-time node (the reference generator, which ticks on its own timer): the spinning
    (main) thread and the EventsExecutor's timer thread run at ``thread_priority``, DDS's threads
    at ``middleware_priority`` (30 asked) below it; with priority 0 nothing is SCHED_FIFO."""
    from ros_harness import Processes

    procs = Processes(tmp_path)
    proc = procs.start_node(
        "reference_generator",
        [
            *("-p", "scenario:=slfm", "-p", "timing:=realtime", "-p", f"thread_priority:={priority}"),
            *("-p", f"middleware_priority:={30 if priority else 0}"),
        ],
    )
    try:
        # Until the scheduling is said: of the loop thread, and with a priority of the timer
        # thread too (was: a fixed 0.5 s after the first); with priority 0 nothing is set, and a
        # window of 0.5 s shows nothing is set later.
        said = "DDS threads" if priority else "loop thread"
        deadline = time.monotonic() + 60.0
        while said not in procs.log("reference_generator") and time.monotonic() < deadline:
            procs.check_alive()
            time.sleep(0.1)
        if not priority:
            time.sleep(0.5)
        policies = thread_policies(proc.pid)
        logs = procs.log("reference_generator")
    finally:
        procs.stop()
    fifo = {name: [p for p in ps if p.startswith("SCHED_FIFO")] for name, ps in policies.items()}
    dds = {name: ps for name, ps in policies.items() if name.startswith("dds.")}
    ours = {name: ps for name, ps in fifo.items() if not name.startswith("dds.")}
    if cpu_wake_latency_now() is not None:  # root: the real-time default's PM QoS request, logged
        assert "CPU wake-up latency 0 us" in logs, logs
    if priority:
        assert "executor timer thread: SCHED_FIFO 50" in logs, logs
        assert sum(len(ps) for ps in ours.values()) >= 2, policies  # the main thread and the timer's
        assert all(p == "SCHED_FIFO 50" for ps in ours.values() for p in ps), policies
        # DDS's threads below the loop (middleware_priority, asked 30 here), above normal processes.
        assert "DDS threads" in logs and "SCHED_FIFO 30" in logs, logs
        assert dds and all(p == "SCHED_FIFO 30" for ps in dds.values() for p in ps), policies
    else:
        assert not any(fifo.values()), policies


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, line: str) -> None:
        self.lines.append(line)

    warning = info


class _Node:
    """What the runner's spin asks of a node: its real-time settings and a logger."""

    def __init__(self, settings: RealtimeSettings) -> None:
        self.realtime = settings
        self.logger = _Logger()

    def get_logger(self) -> _Logger:
        return self.logger


class _Executor:
    """Records whether the collector is on while it spins, then completes the stop."""

    def __init__(self) -> None:
        self.collector_on_while_spinning: list[bool] = []

    def add_node(self, _node: object) -> None:
        pass

    def spin_until_future_complete(self, future: Any, timeout_sec: float) -> None:
        self.collector_on_while_spinning.append(gc.isenabled())
        future.set_result(True)


class _Context:
    def ok(self) -> bool:
        return True


class _Stop:
    def __init__(self) -> None:
        from rclpy.task import Future

        self.budget = 0.0
        self.stopped = Future()

    def request(self) -> None:
        pass


@pytest.mark.parametrize(
    ("asked", "on_while_spinning"),
    [([False, False], False), ([False, True], True), ([True], True)],
)
def test_the_collector_is_off_while_spinning_only_if_every_node_asks(
    asked: list[bool], on_while_spinning: bool
) -> None:
    """Truth: gc.isenabled() seen from inside the executor's spin, and after it (on again), for a
    process whose nodes ask garbage_collection off, not all of them, or on."""
    from egeso_smc_ros.nodes import runner

    nodes = [_Node(RealtimeSettings(garbage_collection=a)) for a in asked]
    executor = _Executor()
    assert gc.isenabled()
    try:
        runner._spin(executor, _Context(), nodes, _Stop())  # type: ignore[arg-type]
    finally:
        gc.unfreeze()  # the spin froze this test process's objects
        gc.enable()
    assert executor.collector_on_while_spinning == [on_while_spinning]
    assert gc.isenabled()
    said = " ".join(nodes[0].logger.lines)
    assert ("garbage collector off" in said) == (not on_while_spinning), said
