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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .core.errors import ConfigurationError, DesignError
from .core.metrics import overshoot, performance_indices, settling_time
from .core.sampled import stamp_seconds
from .core.scenario import Scenario, find_scenario, load_scenario

NODES = ("plant_simulator", "observer", "controller", "reference_generator")
TIMINGS = ("lockstep", "realtime")


@dataclass
class LoopRecord:
    """What the monitor saw, by sample stamp (ns)."""

    truth: dict[int, np.ndarray] = field(default_factory=dict)
    setpoint: dict[int, float] = field(default_factory=dict)
    command: dict[int, float] = field(default_factory=dict)
    plant_status: dict[str, str] = field(default_factory=dict)
    finished: bool = False
    first_wall: float | None = None  # monotonic time of the first and last sample received
    last_wall: float | None = None
    run_wall: float = float("nan")
    armed: bool = False

    def complete(self, timing: str) -> bool:
        """Every sample the simulator reports stepped is here (with its command in lockstep)."""
        try:
            steps = int(float(self.plant_status.get("steps", "nan")))
        except ValueError:
            return False
        if len(self.truth) < steps + 1:
            return False
        last = max(self.truth)
        return timing != "lockstep" or (last in self.command and len(self.setpoint) >= steps + 1)

    cpu_percent: dict[str, float] = field(default_factory=dict)


@dataclass
class BringupResult:
    """A finished run: sample arrays (one row per sample) and the loop figures."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u: np.ndarray
    loop: dict[str, float]
    exit_codes: dict[str, int | None]

    def indices(self, transient_end: float | None = None) -> dict[str, float]:
        """The paper's indices plus overshoot, settling time, peak |u| and peak |x2|."""
        out = performance_indices(self.t, self.y - self.r, self.u)
        mask = self.t < transient_end if transient_end is not None else np.ones(len(self.t), bool)
        r_final, y0 = float(self.r[mask][-1]), float(self.y[0])
        out["overshoot_percent"] = overshoot(self.t[mask], self.y[mask], r_final, y0)
        out["settling_time_s"] = settling_time(self.t[mask], self.y[mask], r_final, y0)
        out["peak_abs_u"] = float(np.max(np.abs(self.u)))
        if self.x.shape[1] >= 2:
            out["peak_abs_x2"] = float(np.max(np.abs(self.x[:, 1])))
        return out


def ros_parameter_file(scenario: Scenario) -> Path | None:
    """config/ros/<scenario>.yaml beside the scenario files, if there is one."""
    path = find_scenario(scenario.source).parent.parent / "ros" / f"{scenario.name}.yaml"
    return path if path.is_file() else None


def _overlay(folder: Path, scenario: str, controller: str, timing: str, duration: float) -> Path:
    """Parameters of this run, given per node name so that they win over the scenario file."""
    shared = f"    scenario: {json.dumps(scenario)}\n    controller: {controller}\n    timing: {timing}\n"
    # "/**/<node>" matches the node in any namespace (a bare "<node>" only at the root).
    text = "".join(f"/**/{node}:\n  ros__parameters:\n{shared}" for node in NODES)
    text = text.replace(
        "/**/plant_simulator:\n  ros__parameters:\n",
        f"/**/plant_simulator:\n  ros__parameters:\n    duration: {duration}\n    required_recorders: 1\n",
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


def _assemble(
    record: LoopRecord, scenario: Scenario, exit_codes: dict[str, int | None], timing: str
) -> BringupResult:
    """Sample arrays from the recorded messages; u_k is the voltage applied over [t_k, t_k+1)."""
    stamps = sorted(record.truth)
    if len(stamps) < 2:
        raise RuntimeError("bringup: the monitor received fewer than two samples")
    if timing == "lockstep" and not record.complete(timing):
        raise RuntimeError(
            f"bringup: incomplete recording ({len(stamps)} samples, {len(record.setpoint)} set points, "
            f"{len(record.command)} commands for {record.plant_status.get('steps')} steps)"
        )
    n = scenario.plant.n
    truth = np.array([record.truth[s] for s in stamps])
    x = truth[:, :n]
    applied = truth[1:, n + 2]  # u_prev of sample k+1 = u applied over [t_k, t_k+1)
    if timing == "lockstep":
        # complete() above guarantees the last command and every set point are here.
        u = np.append(applied, record.command[stamps[-1]])
        r = np.array([record.setpoint.get(s, np.nan) for s in stamps])
    else:
        u = np.append(applied, applied[-1])  # the last command is never applied; hold the one before
        # Real time: the controller holds the latest set point, so do the same here.
        sp_stamps = np.array(sorted(record.setpoint), dtype=np.int64)
        sp_values = np.array([record.setpoint[s] for s in sp_stamps])
        idx = np.searchsorted(sp_stamps, np.array(stamps, dtype=np.int64), side="right") - 1
        r = (
            np.where(idx >= 0, sp_values[np.maximum(idx, 0)], np.nan)
            if len(sp_stamps)
            else np.full(len(stamps), np.nan)
        )
        # The loop may start a few samples before the first set point arrives (the controller
        # holds 0 V until then): the run is analysed from the first set point on.
        known = ~np.isnan(r)
        if not np.any(known):
            raise RuntimeError("bringup: no set point was recorded")
        first = int(np.argmax(known))
        stamps, x, u, r = stamps[first:], x[first:], u[first:], r[first:]
    if np.any(np.isnan(r)):
        missing = int(np.sum(np.isnan(r)))
        raise RuntimeError(f"bringup: {missing} samples without a recorded set point")
    t = np.array([stamp_seconds(s - stamps[0]) for s in stamps])
    y = x @ scenario.plant.C[0]
    status = record.plant_status

    def number(key: str) -> float:
        try:
            return float(status.get(key, "nan"))
        except ValueError:
            return float("nan")

    loop = {
        "steps": number("steps"),
        "missed": number("missed_periods"),
        "latency_p50_s": number("latency_p50_s"),
        "latency_p99_s": number("latency_p99_s"),
        "latency_max_s": number("latency_max_s"),
        "command_timeouts": number("command_timeouts"),
        "run_wall_s": record.run_wall,
        "steps_per_s": number("steps") / record.run_wall if record.run_wall > 0 else float("nan"),
        **{f"cpu_percent_{name}": value for name, value in record.cpu_percent.items()},
    }
    return BringupResult(t, x, y, r, u, loop, exit_codes)


def run_closed_loop(
    scenario_name: str,
    controller: str,
    timing: str = "lockstep",
    duration: float | None = None,
    timeout: float | None = None,
    log_dir: Path | None = None,
) -> BringupResult:
    """Run the four nodes as four processes and return what the monitor recorded.

    Raises
    ------
    ConfigurationError
        For an unknown scenario or controller (checked before anything starts).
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
    record = LoopRecord()
    with tempfile.TemporaryDirectory(prefix="egeso_bringup_") as tmp:
        folder = Path(tmp)
        logs = log_dir or folder
        logs.mkdir(parents=True, exist_ok=True)
        overlay = _overlay(folder, str(find_scenario(scenario_name)), controller, timing, duration)
        base = ros_parameter_file(scenario)
        files = [str(base)] if base else []
        context = rclpy.Context()
        rclpy.init(context=context, args=[])
        from .nodes.executor import LoopExecutor

        monitor = None
        procs: dict[str, subprocess.Popen[bytes]] = {}
        try:
            monitor, arm = _monitor(record, timing, context)
            for name in NODES:
                args = [sys.executable, "-m", f"egeso_smc_ros.nodes.{name}", "--ros-args"]
                for f in [*files, str(overlay)]:
                    args += ["--params-file", f]
                with open(logs / f"{name}.log", "wb") as log:
                    procs[name] = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
            executor = LoopExecutor(monitor, wake_period=0.05)
            deadline = time.monotonic() + timeout
            _spin_until(executor, arm, record, procs, deadline, logs, timing)
        finally:
            exit_codes = _stop(procs)
            if monitor is not None:
                monitor.destroy_node()
            rclpy.try_shutdown(context=context)
    return _assemble(record, scenario, exit_codes, timing)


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
            raise RuntimeError("bringup: interrupted") from None
        for name, proc in procs.items():
            code = proc.poll()
            if code is not None:
                tail = (logs / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                raise RuntimeError(f"bringup: {name} exited early with status {code}: {' | '.join(tail)}")
        if time.monotonic() > deadline:
            raise RuntimeError("bringup: the run did not complete in time (see the node logs)")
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
    args = parser.parse_args(argv)
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    try:
        started = time.monotonic()
        result = run_closed_loop(args.scenario, args.controller, args.mode, args.duration, log_dir=args.logs)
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
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"indices": indices, "loop": loop}, indent=2))
    return 0 if not unclean else 1


if __name__ == "__main__":
    sys.exit(main())
