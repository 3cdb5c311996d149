"""One closed-loop run over ROS: the nodes in a process layout, watched until complete.

:func:`run_closed_loop` starts plant_simulator, observer, controller and reference_generator
(and the recorder) in the chosen process layout with the scenario's parameter file
(config/ros/<scenario>.yaml), stops them with SIGINT when the simulator reports the run
complete, and returns the run (read back from the bag when there is one). ``bringup`` (the main
job's command line), ``compare``, the benchmark and the tests call it.

Process layouts (bench/bench_ros_loop.py measures them side by side):

- ``single`` (default): the four loop nodes and the recorder in one process (measured fastest
  here with a recorder, lockstep and real time alike);
- ``composed``: the four loop nodes in one process, the recorder in its own;
- ``separate``: one process per node, as ``ros2 run`` starts them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core.errors import ConfigurationError
from ..core.sampled import LOCKSTEP, TIMING_MODES
from ..core.scenario import Scenario, load_scenario
from .loop_run import LoopRecord, LoopRun, assemble, loop_figures

NODES = ("plant_simulator", "observer", "controller", "reference_generator")
LAYOUTS = ("single", "composed", "separate")


def process_groups(layout: str, recorder: bool) -> list[tuple[str, ...]]:
    """The nodes of each process of ``layout``; the recorder's process comes first."""
    if layout not in LAYOUTS:
        raise ConfigurationError(f"layout: unknown {layout!r} (known: {', '.join(LAYOUTS)})")
    if layout == "separate":
        return [("recorder",)] * recorder + [(n,) for n in NODES]
    if layout == "single":
        return [(*NODES, "recorder") if recorder else NODES]
    return [("recorder",)] * recorder + [NODES]


def ros_parameter_file(scenario: Scenario) -> Path | None:
    """config/ros/<scenario>.yaml beside the scenario files, if there is one."""
    path = Path(scenario.source).parent.parent / "ros" / f"{scenario.name}.yaml"
    return path if path.is_file() else None


def default_bag_name(scenario: str, controller: str) -> str:
    """<scenario>_<controller>_<start time>, the bag folder name of a run."""
    return f"{Path(scenario).stem}_{controller}_{datetime.now():%Y%m%d_%H%M%S}"


def run_parameters(
    scenario: str,
    controller: str,
    timing: str,
    duration: float,
    bag: Path | None,
    monitor: bool,
    loop_overrides: dict[str, Any] | None = None,
    live: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The parameters of this run as a ROS parameter file, by node name so that they win over
    the scenario's file ("/**/<node>" matches the node in any namespace). ``loop_overrides``
    go to the four loop nodes (e.g. ``{"thread_priority": 0}``); ``live`` (not None: a live
    view runs) to the live view, which the simulator then waits for too."""
    shared = {"scenario": scenario, "controller": controller, "timing": timing}
    params: dict[str, Any] = {
        f"/**/{node}": {"ros__parameters": dict(shared)} for node in (*NODES, "recorder")
    }
    for node in NODES:
        params[f"/**/{node}"]["ros__parameters"].update(loop_overrides or {})
    # The simulator waits for the ground_truth subscribers: the monitor's, the recorder's and the
    # live view's.
    params["/**/plant_simulator"]["ros__parameters"].update(
        duration=float(duration),
        required_recorders=int(monitor) + int(bag is not None) + int(live is not None),
    )
    if live is not None:
        params["/**/live_view"] = {"ros__parameters": dict(live)}
    if bag is not None:
        params["/**/recorder"]["ros__parameters"]["output"] = str(bag)
    return params


def _overlay(
    folder: Path,
    scenario: str,
    controller: str,
    timing: str,
    duration: float,
    bag: Path | None,
    monitor: bool = True,
    loop_overrides: dict[str, Any] | None = None,
    live: dict[str, Any] | None = None,
) -> Path:
    """:func:`run_parameters` written to ``folder/run.yaml``."""
    path = folder / "run.yaml"
    params = run_parameters(scenario, controller, timing, duration, bag, monitor, loop_overrides, live)
    path.write_text(yaml.safe_dump(params))
    return path


@dataclass
class _Monitor:
    """The bringup's own node: /diagnostics always; the run's samples only without a bag."""

    node: Any
    arm: Callable[[], bool]


def _monitor(
    record: LoopRecord,
    timing: str,
    context: object,
    samples: bool,
    on_progress: Callable[[float, int], None] | None = None,
) -> _Monitor:
    """A node that follows the nodes' /diagnostics (run start and end, published and recorded
    counts) and, with ``samples``, records ground truth, set points and commands itself."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from ..nodes.messages import stamp_ns
    from ..nodes.parameters import LOCKSTEP
    from ..nodes.qos import DIAGNOSTICS_QOS, recording_subscription_qos

    node = Node("bringup_monitor", context=context, start_parameter_services=False)
    qos = recording_subscription_qos()

    def on_truth(msg: JointState) -> None:
        record.truth[stamp_ns(msg.header.stamp)] = np.array(msg.position, dtype=float)

    def on_setpoint(msg: JointState) -> None:
        record.setpoint[stamp_ns(msg.header.stamp)] = float(msg.position[0])

    def on_command(msg: JointState) -> None:
        record.command[stamp_ns(msg.header.stamp)] = float(msg.effort[0])

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            record.note_status(status.name, values)
            if status.name.endswith("plant_simulator"):
                record.plant_status = values
                record.finished = values.get("finished") == "True"
                if record.first_wall is None and values.get("started") == "True":
                    record.first_wall = time.monotonic()
                if on_progress is not None and values.get("started") == "True":
                    on_progress(float(values.get("sim_time_s", "nan")), int(values.get("steps", "0")))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, DIAGNOSTICS_QOS)
    if not samples:
        return _Monitor(node, lambda: True)
    # Samples published before a match completes (the publishers' history), or while this process
    # lags (the subscription's depth), arrive.
    setpoint_sub = node.create_subscription(JointState, "setpoint", on_setpoint, qos)
    command_sub = None
    if timing == LOCKSTEP:  # in real time u comes from ground_truth's u_prev (one delivery fewer)
        command_sub = node.create_subscription(JointState, "command", on_command, qos)

    def arm() -> bool:
        """Subscribe to ground_truth once the other recordings are matched: the simulator waits
        for that subscriber (required_recorders), so no sample can start unrecorded."""
        if record.armed:
            return True
        if setpoint_sub.get_publisher_count() and (command_sub is None or command_sub.get_publisher_count()):
            node.create_subscription(JointState, "ground_truth", on_truth, qos)
            record.armed = True
        return record.armed

    return _Monitor(node, arm)


def run_closed_loop(
    scenario_name: str,
    controller: str,
    timing: str = LOCKSTEP,
    duration: float | None = None,
    timeout: float | None = None,
    log_dir: Path | None = None,
    bag: Path | None = None,
    layout: str = "single",
    watch_samples: bool = True,
    loop_overrides: dict[str, Any] | None = None,
    on_progress: Callable[[float, int], None] | None = None,
    live: dict[str, Any] | None = None,
) -> LoopRun:
    """Run the loop in the processes of ``layout`` and return the run.

    With ``bag`` the recorder writes every loop topic into that rosbag2 folder; it is stopped
    first, once it has recorded every message the nodes report published, and the run returned
    is read back from the bag. Without, the bringup's monitor subscribes to the samples itself,
    unless ``watch_samples`` is false: then nothing but the loop itself takes the samples, and
    the run returned holds the loop figures only (``loop``, ``exit_codes``; no samples).
    ``loop_overrides``: parameters for the four loop nodes (e.g. ``{"thread_priority": 0}`` for
    normal scheduling in real time). ``on_progress(sim_time_s, steps)`` is called with each
    status of the running simulator (once a second; e.g. a :class:`~.progress.Progress`).
    ``live``: run the live view (``live_view``, a process of its own) with these parameters
    (``{}``: its defaults, a Foxglove viewer on ws://127.0.0.1:8765).

    Raises
    ------
    ConfigurationError
        For an unknown scenario, controller or layout, or a bag path that exists already
        (checked before anything starts).
    RuntimeError
        If a node exits early, the run does not complete within ``timeout``, or the recording
        is incomplete.
    """
    import rclpy

    scenario = load_scenario(scenario_name)
    groups, duration, timeout = _checked_run(scenario, controller, timing, layout, duration, timeout, bag)
    if live is not None:
        groups.append(("live_view",))  # its own process: its work never runs on the loop's thread
    record = LoopRecord()
    with tempfile.TemporaryDirectory(prefix="egeso_bringup_") as tmp:
        folder = Path(tmp)
        logs = log_dir or folder
        logs.mkdir(parents=True, exist_ok=True)
        source = scenario.source  # resolved once, by load_scenario
        watch = bag is None and watch_samples
        overlay = _overlay(folder, source, controller, timing, duration, bag, watch, loop_overrides, live)
        base = ros_parameter_file(scenario)
        files = [str(base)] if base else []
        context = rclpy.Context()
        rclpy.init(context=context, args=[])
        from ..nodes.runner import loop_executor

        monitor = None
        procs: dict[str, subprocess.Popen[bytes]] = {}
        try:
            monitor = _monitor(record, timing, context, samples=watch, on_progress=on_progress)
            _start_processes(procs, groups, [*files, str(overlay)], logs)
            executor = loop_executor(context)
            executor.add_node(monitor.node)
            deadline = time.monotonic() + timeout
            _spin_until(executor, monitor.arm, record, procs, deadline, logs, timing, watch)
            if bag is not None:
                _wait_for_recorder(executor, record)
        finally:
            # The recorder and the live view first, while the publishers are up: they take what is pending.
            with_recorder = {k: v for k, v in procs.items() if "recorder" in k or k == "live_view"}
            exit_codes = _stop(with_recorder, grace=15.0)
            exit_codes.update(_stop({k: v for k, v in procs.items() if k not in with_recorder}))
            if monitor is not None:
                monitor.node.destroy_node()
            rclpy.try_shutdown(context=context)
    if bag is not None:
        record = _read_back(bag, scenario, record)
    if bag is None and not watch:
        return figures_only(record, exit_codes)
    return assemble(record, scenario, exit_codes, timing)


def _checked_run(
    scenario: Scenario,
    controller: str,
    timing: str,
    layout: str,
    duration: float | None,
    timeout: float | None,
    bag: Path | None,
) -> tuple[list[tuple[str, ...]], float, float]:
    """The arguments of :func:`run_closed_loop`, checked before anything starts: the process
    groups of ``layout``, the duration (default: the scenario's horizon) and the timeout."""
    scenario.controller_spec(controller)
    if timing not in TIMING_MODES:
        raise ConfigurationError(f"mode: unknown {timing!r} (known: {', '.join(TIMING_MODES)})")
    groups = process_groups(layout, bag is not None)
    duration = scenario.horizon if duration is None else float(duration)
    if not duration > 0:
        raise ConfigurationError(f"duration: must be positive, got {duration}")
    timeout = timeout if timeout is not None else 120.0 + 20.0 * duration
    if bag is not None and bag.exists():
        raise ConfigurationError(f"bag {bag} exists already; not overwriting")
    return groups, duration, timeout


def _start_processes(
    procs: dict[str, subprocess.Popen[bytes]], groups: Sequence[tuple[str, ...]], files: list[str], logs: Path
) -> None:
    """One process per group, its output into ``logs/<group>.log``; added to ``procs`` as started."""
    for group in groups:
        name = "+".join(group)
        with open(logs / f"{name}.log", "wb") as log:
            procs[name] = subprocess.Popen(node_command(group, files), stdout=log, stderr=subprocess.STDOUT)


def _read_back(bag: Path, scenario: Scenario, record: LoopRecord) -> LoopRecord:
    """The run as recorded in ``bag``, with the figures only the monitor saw (status, CPU)."""
    from .analysis import record_from_bag

    recorded = record_from_bag(bag, scenario)
    recorded.plant_status = record.plant_status or recorded.plant_status
    recorded.run_wall, recorded.cpu_percent = record.run_wall, record.cpu_percent
    return recorded


def figures_only(record: LoopRecord, exit_codes: dict[str, int | None]) -> LoopRun:
    """A run of which only the loop figures were watched (no samples)."""
    empty = np.zeros(0)
    loop = loop_figures(record)
    return LoopRun(empty, np.zeros((0, 0)), empty, empty, empty, loop, exit_codes)


def node_command(group: tuple[str, ...], param_files: list[str]) -> list[str]:
    """The command line of one process: a node's own module alone, else the composed runner."""
    if len(group) == 1:
        args = [sys.executable, "-m", f"egeso_smc_ros.nodes.{group[0]}", "--ros-args"]
    else:
        args = [sys.executable, "-m", "egeso_smc_ros.nodes.composed", *group, "--ros-args"]
    for f in param_files:
        args += ["--params-file", f]
    return args


def _spin_until(
    executor: Any,
    arm: Callable[[], bool],
    record: LoopRecord,
    procs: dict[str, subprocess.Popen[bytes]],
    deadline: float,
    logs: Path,
    timing: str,
    samples: bool,
) -> None:
    """Spin the monitor until the simulator says the run is complete; CPU use of each process
    between the start of the run and its end goes into ``record.cpu_percent``."""
    from rclpy.executors import ExternalShutdownException

    cpu_start: dict[str, float] = {}
    while not record.finished:
        arm()
        if not cpu_start and record.first_wall is not None:
            cpu_start = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        try:
            executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            raise RuntimeError("interrupted") from None
        for name, proc in procs.items():
            code = proc.poll()
            if code is not None:
                tail = (logs / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                raise RuntimeError(f"{name} exited early with status {code}: {' | '.join(tail)}")
        if time.monotonic() > deadline:
            raise RuntimeError("the run did not complete in time (see the node logs)")
    cpu_end = {name: cpu_seconds(p.pid) for name, p in procs.items()}
    try:
        record.run_wall = float(record.plant_status.get("run_wall_s", "nan"))
    except ValueError:
        record.run_wall = float("nan")
    if cpu_start and record.first_wall is not None:
        span = time.monotonic() - record.first_wall
        record.cpu_percent = {name: 100.0 * (cpu_end[name] - cpu_start[name]) / span for name in procs}
    if samples:
        # The final status can overtake the last samples (another topic): wait for them.
        settle = time.monotonic() + 3.0
        while not record.complete(timing) and time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)


def _wait_for_recorder(executor: Any, record: LoopRecord, timeout: float = 30.0) -> None:
    """Spin until the recorder reports every message the nodes report published (on topics whose
    count has stopped growing); warn after ``timeout`` s."""
    end = time.monotonic() + timeout
    behind = record.recorder_behind()
    while behind and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        behind = record.recorder_behind()
    if behind:
        print(f"bringup: the recorder is behind after {timeout:.0f} s: {behind}", file=sys.stderr)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process (Linux /proc), nan where unavailable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _stop(procs: dict[str, subprocess.Popen[bytes]], grace: float = 2.0) -> dict[str, int | None]:
    """SIGINT every process, wait up to ``grace`` s, then SIGKILL what is left."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    end = time.monotonic() + grace
    codes: dict[str, int | None] = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            codes[name] = None  # did not stop within the grace period
    return codes


def loop_parameters(items: list[str]) -> dict[str, Any]:
    """A ROS parameter of the loop nodes (repeat): a number or boolean as such, anything else as
    the string given, e.g. setpoint_profile='{type: chirp, ...}'."""
    params: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigurationError(f"--set {item!r}: expected PARAMETER=VALUE")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        if isinstance(value, str):  # YAML 1.1 reads 5e-4 as a string
            try:
                value = float(text)
            except ValueError:
                pass
        params[key.strip()] = value if isinstance(value, (bool, int, float)) else text
    return params
