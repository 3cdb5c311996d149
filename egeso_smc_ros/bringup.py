"""The main job: the closed loop over ROS topics, four nodes in four processes.

Usage::

    python -m egeso_smc_ros.bringup --scenario slfm --controller proposed \\
        [--mode lockstep|realtime] [--duration S] [--json FILE]

Starts plant_simulator, observer, controller and reference_generator as separate processes with
the scenario's parameter file (config/ros/<scenario>.yaml), watches the run from a small monitor
node, stops the nodes with SIGINT when the simulator reports the run complete, and prints the
paper's indices and the loop figures (steps, missed periods, latency).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from .core.errors import ConfigurationError, DesignError
from .core.scenario import Scenario, find_scenario, load_scenario
from .loop_run import LoopRecord, LoopRun, assemble

NODES = ("plant_simulator", "observer", "controller", "reference_generator")
TIMINGS = ("lockstep", "realtime")


def ros_parameter_file(scenario: Scenario) -> Path | None:
    """config/ros/<scenario>.yaml beside the scenario files, if there is one."""
    path = find_scenario(scenario.source).parent.parent / "ros" / f"{scenario.name}.yaml"
    return path if path.is_file() else None


def default_bag_name(scenario: str, controller: str) -> str:
    """<scenario>_<controller>_<start time>, the bag folder name of a run."""
    return f"{Path(scenario).stem}_{controller}_{datetime.now():%Y%m%d_%H%M%S}"


def _overlay(
    folder: Path, scenario: str, controller: str, timing: str, duration: float, bag: Path | None
) -> Path:
    """Parameters of this run, given per node name so that they win over the scenario file."""
    shared = f"    scenario: {json.dumps(scenario)}\n    controller: {controller}\n    timing: {timing}\n"
    # "/**/<node>" matches the node in any namespace (a bare "<node>" only at the root).
    text = "".join(f"/**/{node}:\n  ros__parameters:\n{shared}" for node in (*NODES, "recorder"))
    # The simulator waits for the monitor's ground_truth subscription (and the recorder's).
    text = text.replace(
        "/**/plant_simulator:\n  ros__parameters:\n",
        f"/**/plant_simulator:\n  ros__parameters:\n    duration: {duration}\n"
        f"    required_recorders: {1 if bag is None else 2}\n",
    )
    if bag is not None:
        text = text.replace(
            "/**/recorder:\n  ros__parameters:\n",
            f"/**/recorder:\n  ros__parameters:\n    output: {json.dumps(str(bag))}\n",
        )
    path = folder / "run.yaml"
    path.write_text(text)
    return path


def _monitor(record: LoopRecord, timing: str, context: object) -> tuple[Any, Callable[[], bool]]:
    """A node that records ground truth, set points, commands and the simulator's status, and
    the function that arms it (see ``arm``)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from .nodes.common import DIAGNOSTICS_QOS, LOCKSTEP, recorded_qos, stamp_ns

    node = Node("bringup_monitor", context=context, start_parameter_services=False)
    qos = recorded_qos()

    def on_truth(msg: JointState) -> None:
        record.truth[stamp_ns(msg.header.stamp)] = np.array(msg.position, dtype=float)
        record.last_wall = time.monotonic()
        if record.first_wall is None:
            record.first_wall = record.last_wall

    def on_setpoint(msg: JointState) -> None:
        record.setpoint[stamp_ns(msg.header.stamp)] = float(msg.position[0])

    def on_command(msg: JointState) -> None:
        record.command[stamp_ns(msg.header.stamp)] = float(msg.effort[0])

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            record.note_status(status.name, {kv.key: kv.value for kv in status.values})
            if status.name.endswith("plant_simulator"):
                record.plant_status = {kv.key: kv.value for kv in status.values}
                record.finished = record.plant_status.get("finished") == "True"

    # recorded_qos: samples published before a match completes, or while this process lags, arrive.
    setpoint_sub = node.create_subscription(JointState, "setpoint", on_setpoint, qos)
    command_sub = None
    if timing == LOCKSTEP:  # in real time u comes from ground_truth's u_prev (one delivery fewer)
        command_sub = node.create_subscription(JointState, "command", on_command, qos)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, DIAGNOSTICS_QOS)

    def arm() -> bool:
        """Subscribe to ground_truth once the other recordings are matched: the simulator waits
        for that subscriber (required_recorders), so no sample can start unrecorded."""
        if record.armed:
            return True
        if setpoint_sub.get_publisher_count() and (command_sub is None or command_sub.get_publisher_count()):
            node.create_subscription(JointState, "ground_truth", on_truth, qos)
            record.armed = True
        return record.armed

    return node, arm


def run_closed_loop(
    scenario_name: str,
    controller: str,
    timing: str = "lockstep",
    duration: float | None = None,
    timeout: float | None = None,
    log_dir: Path | None = None,
    bag: Path | None = None,
) -> LoopRun:
    """Run the four nodes as four processes and return what the monitor recorded.

    With ``bag`` a fifth process, the recorder, writes every loop topic into that rosbag2
    folder; it is stopped first, once it has recorded every message the nodes report published.

    Raises
    ------
    ConfigurationError
        For an unknown scenario or controller, or a bag path that exists already (checked before
        anything starts).
    RuntimeError
        If a node exits early or the run does not complete within ``timeout``.
    """
    import rclpy

    scenario = load_scenario(scenario_name)
    scenario.controller_spec(controller)
    if timing not in TIMINGS:
        raise ConfigurationError(f"mode: unknown {timing!r} (known: {', '.join(TIMINGS)})")
    duration = scenario.horizon if duration is None else float(duration)
    if not duration > 0:
        raise ConfigurationError(f"duration: must be positive, got {duration}")
    timeout = timeout if timeout is not None else 120.0 + 20.0 * duration
    if bag is not None and bag.exists():
        raise ConfigurationError(f"bag {bag} exists already; not overwriting")
    record = LoopRecord()
    with tempfile.TemporaryDirectory(prefix="egeso_bringup_") as tmp:
        folder = Path(tmp)
        logs = log_dir or folder
        logs.mkdir(parents=True, exist_ok=True)
        overlay = _overlay(folder, str(find_scenario(scenario_name)), controller, timing, duration, bag)
        base = ros_parameter_file(scenario)
        files = [str(base)] if base else []
        context = rclpy.Context()
        rclpy.init(context=context, args=[])
        from .nodes.executor import LoopExecutor

        monitor = None
        procs: dict[str, subprocess.Popen[bytes]] = {}
        try:
            monitor, arm = _monitor(record, timing, context)
            for name in ("recorder", *NODES) if bag is not None else NODES:
                args = [sys.executable, "-m", f"egeso_smc_ros.nodes.{name}", "--ros-args"]
                for f in [*files, str(overlay)]:
                    args += ["--params-file", f]
                with open(logs / f"{name}.log", "wb") as log:
                    procs[name] = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
            executor = LoopExecutor(monitor, wake_period=0.05)
            deadline = time.monotonic() + timeout
            _spin_until(executor, arm, record, procs, deadline, logs, timing)
            if bag is not None:
                _wait_for_recorder(executor, record)
        finally:
            # The recorder first, while its publishers are still up; it takes what is pending.
            exit_codes = _stop({k: v for k, v in procs.items() if k == "recorder"}, grace=15.0)
            exit_codes.update(_stop({k: v for k, v in procs.items() if k != "recorder"}))
            if monitor is not None:
                monitor.destroy_node()
            rclpy.try_shutdown(context=context)
    return assemble(record, scenario, exit_codes, timing)


def _spin_until(
    executor: Any,
    arm: Callable[[], bool],
    record: LoopRecord,
    procs: dict[str, subprocess.Popen[bytes]],
    deadline: float,
    logs: Path,
    timing: str,
) -> None:
    """Spin the monitor until the simulator says the run is complete; CPU use of each node
    between the first sample and the end goes into ``record.cpu_percent``."""
    from rclpy.executors import ExternalShutdownException

    cpu_start: dict[str, float] = {}
    while not record.finished:
        arm()
        if not cpu_start and record.first_wall is not None:
            cpu_start = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        try:
            executor.spin_once()
        except ExternalShutdownException:
            raise RuntimeError("interrupted") from None
        for name, proc in procs.items():
            code = proc.poll()
            if code is not None:
                tail = (logs / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                raise RuntimeError(f"{name} exited early with status {code}: {' | '.join(tail)}")
        if time.monotonic() > deadline:
            raise RuntimeError("the run did not complete in time (see the node logs)")
    # The final status can overtake the last samples (another topic): wait for them.
    settle = time.monotonic() + 3.0
    while not record.complete(timing) and time.monotonic() < settle:
        executor.spin_once()
    span = (record.last_wall or 0.0) - (record.first_wall or 0.0)
    if cpu_start and span > 0:
        record.cpu_percent = {
            name: 100.0 * (cpu_seconds(p.pid) - cpu_start[name]) / span for name, p in procs.items()
        }
    record.run_wall = span


def _wait_for_recorder(executor: Any, record: LoopRecord, timeout: float = 30.0) -> None:
    """Spin until the recorder reports every message the nodes report published (on topics whose
    count has stopped growing); warn after ``timeout`` s."""
    end = time.monotonic() + timeout
    behind = record.recorder_behind()
    while behind and time.monotonic() < end:
        executor.spin_once()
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
    """SIGINT every node, wait up to ``grace`` s, then SIGKILL what is left."""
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="slfm")
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--mode", choices=TIMINGS, default="lockstep")
    parser.add_argument("--duration", type=float, help="run length [s] (default: the scenario horizon)")
    parser.add_argument("--json", type=Path, help="write indices and loop figures to this file")
    parser.add_argument("--logs", type=Path, help="keep the node logs in this folder")
    parser.add_argument(
        "--bag-dir",
        type=Path,
        default=Path("out/bags"),
        help="record a bag into <bag-dir>/<scenario>_<controller>_<start time> (default: out/bags)",
    )
    parser.add_argument("--no-bag", action="store_true", help="record no bag")
    args = parser.parse_args(argv)
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    bag = None if args.no_bag else args.bag_dir / default_bag_name(args.scenario, args.controller)
    try:
        started = time.monotonic()
        result = run_closed_loop(
            args.scenario, args.controller, args.mode, args.duration, log_dir=args.logs, bag=bag
        )
        wall = time.monotonic() - started
        scenario = load_scenario(args.scenario)
    except (ConfigurationError, DesignError, RuntimeError) as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2
    indices = result.indices(scenario.transient_end)
    loop = {**result.loop, "wall_time_s": wall}
    print(
        f"{scenario.name} / {scenario.label(args.controller)} over ROS ({args.mode}), "
        f"{result.t[-1]:.3f} s, {len(result.t)} samples"
    )
    for key in ("IAE", "ISE", "ITAE", "ITSE", "control_ITAE"):
        print(f"  {key:<13} {indices[key]:.6g}")
    print(f"  overshoot     {indices['overshoot_percent']:.3f} %")
    print(f"  settling time {indices['settling_time_s']:.3f} s (2 %)")
    if "peak_abs_x2" in indices:
        print(
            f"  peak |x2|     {indices['peak_abs_x2']:.5g}"
            + (" rad (alpha)" if scenario.name == "slfm" else "")
        )
    print(
        f"loop: {loop['steps']:.0f} steps, {loop['missed']:.0f} missed periods, latency p50 "
        f"{loop['latency_p50_s'] * 1e3:.3f} ms, p99 {loop['latency_p99_s'] * 1e3:.3f} ms; "
        f"{loop['steps_per_s']:.0f} steps/s while running"
    )
    cpu = {k.removeprefix("cpu_percent_"): v for k, v in loop.items() if k.startswith("cpu_percent_")}
    if cpu:
        print("cpu: " + ", ".join(f"{name} {value:.0f} %" for name, value in cpu.items()))
    unclean = [n for n, c in result.exit_codes.items() if c not in (0, -signal.SIGINT)]
    if unclean:
        print(f"bringup: nodes that did not stop cleanly: {unclean} ({result.exit_codes})", file=sys.stderr)
    if bag is not None:
        print(f"bag: {bag} (python -m egeso_smc_ros.analyze {bag})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        report: dict[str, Any] = {"indices": indices, "loop": loop}
        if bag is not None:
            report["bag"] = str(bag)
        args.json.write_text(json.dumps(report, indent=2))
    return 0 if not unclean else 1


if __name__ == "__main__":
    sys.exit(main())
