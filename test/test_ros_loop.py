"""End-to-end tests of the ROS closed loop: four node processes, real DDS, real signals.

The tests start node processes in the module's own DDS domain (the ``ros_domain`` fixture)
and check them against a truth that does not come from the ROS side:

Truths
------
core sampled simulation
    ``simulate(load_scenario(s).build_loop(c), T, step, mode="sampled")`` computes the
    sampled-data loop in one process with the same core blocks the nodes hold. A lockstep
    run over ROS must reproduce it sample by sample: same time grid, x, u and r to 1e-9
    (:func:`test_lockstep_equals_core_sampled_simulation`), and the bringup CLI's indices
    must equal the core's ``summary`` (``performance_indices`` plus overshoot, settling
    time, peak |u| and |x2|) over the same run (:func:`test_bringup_cli_reports_core_indices`).
the sample count implied by the duration
    ``round(T / step)`` plant steps and ``round(T / step) + 1`` samples; the simulator's own
    step count on /diagnostics must say the same.
the operating system
    Exit statuses, the time from a signal to exit, and the text a process wrote to its
    stdout/stderr files (no ``Traceback``, no ``ERROR``; one line for a configuration error)
    (:func:`test_node_alone_waits_for_peers`, :func:`test_signal_stops_running_loop`,
    :func:`test_bad_scenario_or_controller_exits_2_with_one_line`,
    :func:`test_rejected_parameter_exits_2_with_one_line`,
    :func:`test_malformed_params_file_fails_cleanly`).
the run itself
    Two lockstep runs of the same configuration must give bit-identical arrays
    (:func:`test_lockstep_is_deterministic`).
an independent listener
    While a loop runs until stopped, this process subscribes to ``ground_truth`` (reliable
    QoS) and sees sim time advance in 1 ms steps before the nodes are signalled.

Lockstep recordings
-------------------
``bringup`` refuses to return an incomplete lockstep recording (RuntimeError "bringup:
incomplete recording ..."): its monitor subscribes to ``ground_truth``, which the simulator
waits for, only once its ``setpoint`` and ``command`` subscriptions are matched, and after
"finished" it keeps spinning until every sample and the last command are recorded. So each
lockstep test here runs the loop once and compares what it returns exactly.

The module takes about two minutes on a two-core machine.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from egeso_smc_ros.core.metrics import performance_indices
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import SimulationResult, simulate
from egeso_smc_ros.runs import closed_loop
from egeso_smc_ros.runs.loop_run import LoopRun

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.slow, pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[1]
NODES = ("plant_simulator", "observer", "controller", "reference_generator")
SLFM_PARAMS = ROOT / "config" / "ros" / "slfm.yaml"
INDEX_KEYS = (
    "IAE",
    "ISE",
    "ITAE",
    "ITSE",
    "control_ITAE",
    "overshoot_percent",
    "settling_time_s",
    "peak_abs_u",
    "peak_abs_x2",
)
TOL = 1e-9
RUN_TIMEOUT = 90.0  # [s] one bringup run (a 2 s lockstep run takes about 8 s here)
STOP_WITHIN = 2.0  # [s] from a signal to the exit of a node
#: Exit statuses of a node stopped by SIGINT/SIGTERM. rclpy installs handlers for both
#: signals that shut the context down; run_node then returns 0, which is what happens here.
#: -2 / -15 (killed by the signal itself) would also be an orderly end.
SIGNAL_EXITS = (0, -signal.SIGINT, -signal.SIGTERM)


# ---------------------------------------------------------------- node processes
@dataclass
class NodeProcess:
    """A node (or bringup) subprocess with its stdout and stderr in files."""

    name: str
    proc: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path

    def output(self) -> str:
        return self.stdout.read_text(errors="replace") + self.stderr.read_text(errors="replace")

    def lines(self) -> list[str]:
        return [line for line in self.output().splitlines() if line.strip()]

    def wait(self, within: float, start: float | None = None) -> tuple[int | None, float]:
        start = time.monotonic() if start is None else start
        try:
            code = self.proc.wait(timeout=max(0.0, start + within - time.monotonic()))
        except subprocess.TimeoutExpired:
            code = None
        return code, time.monotonic() - start


def exit_times(procs: Sequence[NodeProcess], start: float, limit: float = 10.0) -> dict[str, tuple]:
    """(exit status, seconds from ``start``) of each process, polled every 10 ms; status None
    for a process still running ``limit`` s after ``start``. Waiting past the 2 s budget
    tells a slow exit from a hang in the failure message."""
    times: dict[str, tuple] = {}
    while len(times) < len(procs) and time.monotonic() - start < limit:
        for p in procs:
            if p.name not in times and p.proc.poll() is not None:
                times[p.name] = (p.proc.returncode, time.monotonic() - start)
        time.sleep(0.01)
    return {p.name: times.get(p.name, (None, limit)) for p in procs}


def child_env() -> dict[str, str]:
    """This process's environment (with the fixture's ROS_DOMAIN_ID), output unbuffered."""
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


def start(folder: Path, name: str, args: Sequence[str], tag: str = "") -> NodeProcess:
    """Start ``python -m ARGS`` in the repository root, output to files in ``folder``."""
    label = f"{name}{'-' + tag if tag else ''}"
    out, err = folder / f"{label}.out", folder / f"{label}.err"
    with open(out, "wb") as fo, open(err, "wb") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", *args], cwd=ROOT, env=child_env(), stdout=fo, stderr=fe
        )
    return NodeProcess(name, proc, out, err)


def start_node(folder: Path, node: str, ros_args: Sequence[str], tag: str = "") -> NodeProcess:
    return start(folder, node, [f"egeso_smc_ros.nodes.{node}", "--ros-args", *ros_args], tag)


@contextmanager
def cleanup(procs: list[NodeProcess]) -> Iterator[list[NodeProcess]]:
    """Kill whatever is still running of ``procs`` on the way out, pass or fail."""
    try:
        yield procs
    finally:
        for p in procs:
            if p.proc.poll() is None:
                p.proc.kill()
        for p in procs:
            try:
                p.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass


def no_traceback(p: NodeProcess) -> None:
    assert "Traceback" not in p.output(), f"{p.name} printed a traceback:\n{p.output()}"


# ---------------------------------------------------------------- truth: the core
def core_sampled(scenario_name: str, controller: str, duration: float) -> SimulationResult:
    scenario = load_scenario(scenario_name)
    return simulate(scenario.build_loop(controller), duration, scenario.step, mode="sampled")


# ---------------------------------------------------------------- bringup runs in process
def lockstep_run(scenario_name: str, controller: str, duration: float) -> LoopRun:
    """One ``closed_loop.run_closed_loop`` in lockstep; any failure propagates."""
    return closed_loop.run_closed_loop(
        scenario_name, controller, "lockstep", duration=duration, timeout=RUN_TIMEOUT
    )


_RUNS: dict[tuple[str, str, float], LoopRun] = {}


def cached_lockstep_run(scenario_name: str, controller: str, duration: float) -> LoopRun:
    """One run per configuration and module (the determinism test compares a second one)."""
    key = (scenario_name, controller, duration)
    if key not in _RUNS:
        _RUNS[key] = lockstep_run(*key)
    return _RUNS[key]


# ---------------------------------------------------------------- 3. nodes started alone
# First in the module: no participant of an earlier run can linger in the domain yet.
@pytest.mark.parametrize("node", NODES)
def test_node_alone_waits_for_peers(ros_domain: int, tmp_path: Path, node: str) -> None:
    """Alone for 3 s: still running, quiet; SIGINT then stops it within 2 s with status 0."""
    p = start_node(tmp_path, node, ["--params-file", str(SLFM_PARAMS)])
    with cleanup([p]):
        code, _ = p.wait(3.0)
        assert code is None, f"{node} exited alone with status {code}:\n{p.output()}"
        sent = time.monotonic()
        p.proc.send_signal(signal.SIGINT)
        code, elapsed = exit_times([p], sent)[node]
        assert code == 0, f"{node}: status {code} {elapsed:.2f} s after SIGINT:\n{p.output()}"
        assert elapsed <= STOP_WITHIN, f"{node} took {elapsed:.2f} s to stop after SIGINT"
        no_traceback(p)
        assert "ERROR" not in p.output(), p.output()
        if node == "plant_simulator":
            assert "waiting for peers" in p.output()
            assert "peers found" not in p.output(), "the simulator started a run without peers"


# ---------------------------------------------------------------- 1. lockstep == core
@pytest.mark.parametrize(
    ("scenario_name", "controller", "duration"),
    [
        ("slfm", "proposed", 2.0),
        ("example2", "egesobc", 1.0),  # EGESOBC: the compensator has a state of its own
        ("example1", "lesosmc", 1.0),  # the voltage saturates from the first samples
    ],
)
def test_lockstep_equals_core_sampled_simulation(
    ros_domain: int, scenario_name: str, controller: str, duration: float
) -> None:
    """Four processes over DDS compute what the core's sampled mode computes in one."""
    ref = core_sampled(scenario_name, controller, duration)
    if controller == "egesobc":
        assert load_scenario(scenario_name).build_loop(controller).controller.state_dim > 0
    if controller == "lesosmc":
        assert ref.saturated[:20].any(), "the case is meant to saturate early"
    res = cached_lockstep_run(scenario_name, controller, duration)

    steps = round(duration / load_scenario(scenario_name).step)
    assert len(ref.t) == steps + 1
    assert len(res.t) == len(ref.t)
    np.testing.assert_array_equal(res.t, ref.t)
    np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=TOL)
    np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=TOL)
    np.testing.assert_allclose(res.r, ref.r, rtol=0, atol=TOL)
    assert res.loop["steps"] == steps


# ---------------------------------------------------------------- 6. determinism
def test_lockstep_is_deterministic(ros_domain: int) -> None:
    """A second 1 s run gives bit-identical arrays (the first is shared with test 1)."""
    first = cached_lockstep_run("example1", "lesosmc", 1.0)
    second = lockstep_run("example1", "lesosmc", 1.0)
    for name in ("t", "x", "y", "r", "u"):
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name), err_msg=name)
    assert second.loop["steps"] == first.loop["steps"] == 1000


# ---------------------------------------------------------------- 2. the bringup CLI
def _close(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=0.0, abs_tol=TOL)


def test_bringup_cli_reports_core_indices(ros_domain: int, tmp_path: Path) -> None:
    """``python -m egeso_smc_ros.bringup`` exits 0, prints and writes the core's indices, and
    records a bag from which the analysis computes the same indices."""
    duration, scenario_name = 1.5, "slfm"
    scenario = load_scenario(scenario_name)
    ref = core_sampled(scenario_name, "proposed", duration)
    truth = ref.summary(scenario.transient_end)
    assert set(INDEX_KEYS) <= truth.keys()
    for key, value in performance_indices(ref.t, ref.e, ref.u).items():
        assert truth[key] == value
    samples = round(duration / scenario.step) + 1

    out_json = tmp_path / "run.json"
    args = ["egeso_smc_ros.bringup", "--scenario", scenario_name, "--controller", "proposed"]
    args += ["--duration", str(duration), "--json", str(out_json), "--bag-dir", str(tmp_path / "bags")]
    p = start(tmp_path, "bringup", args)
    with cleanup([p]):
        code, elapsed = p.wait(RUN_TIMEOUT)
        assert code is not None, f"bringup still running after {elapsed:.0f} s:\n{p.output()}"
    stdout, stderr = p.stdout.read_text(), p.stderr.read_text()
    data = json.loads(out_json.read_text()) if out_json.is_file() else None

    assert code == 0, f"status {code}:\n{stdout}\n{stderr}"
    no_traceback(p)
    assert data is not None, "no JSON file written"
    # What it prints: a header with the sample count, the indices and the loop figures.
    assert f"{samples} samples" in stdout, stdout
    for key in ("IAE", "ISE", "ITAE", "ITSE", "control_ITAE"):
        match = re.search(rf"^\s+{key}\s+(\S+)$", stdout, re.MULTILINE)
        assert match, f"{key} not printed:\n{stdout}"
        assert float(match[1]) == pytest.approx(truth[key], rel=1e-5), key
    for label in ("overshoot", "settling time", "peak |x2|"):
        assert label in stdout, f"{label} not printed:\n{stdout}"
    assert re.search(rf"^loop: {samples - 1} steps, 0 missed periods", stdout, re.MULTILINE), stdout

    assert set(data) == {"indices", "loop", "bag"}
    indices, loop = data["indices"], data["loop"]
    assert set(indices) == set(INDEX_KEYS)
    for key in INDEX_KEYS:
        assert _close(indices[key], truth[key]), f"{key}: ROS {indices[key]!r}, core {truth[key]!r}"
    assert {"steps", "missed", "latency_p50_s", "latency_p99_s"} <= loop.keys()
    assert loop["steps"] == samples - 1 == 1500
    assert loop["missed"] == 0  # lockstep never misses a period
    assert 0 < loop["latency_p50_s"] <= loop["latency_p99_s"] < RUN_TIMEOUT

    # The bag it recorded (named after scenario and controller) gives the same indices.
    bag = Path(data["bag"])
    assert bag.parent == tmp_path / "bags" and bag.name.startswith("slfm_proposed_"), bag
    assert (bag / "metadata.yaml").is_file(), "the bag was not closed"
    from egeso_smc_ros.runs.analysis import analyze_bag

    analysed = analyze_bag(bag)
    assert not analysed.truncated and analysed.notes == [], analysed.notes
    assert len(analysed.run.t) == samples
    for key in INDEX_KEYS:
        assert _close(analysed.indices[key], indices[key]), f"{key}: bag {analysed.indices[key]!r}"


# ---------------------------------------------------------------- 4. signals in a running loop
def wait_for_samples(minimum: int, timeout: float, procs: list[NodeProcess]) -> list[int]:
    """Stamps [ns] of ``ground_truth`` seen from this process until ``minimum`` arrived."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    context = rclpy.Context()
    rclpy.init(context=context, args=[], signal_handler_options=SignalHandlerOptions.NO)
    stamps: list[int] = []
    try:
        node = rclpy.create_node("ros_loop_test_listener", context=context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(
            JointState,
            "ground_truth",
            lambda m: stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec),
            qos,
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout
        while len(stamps) < minimum and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            dead = [f"{p.name}: {p.proc.returncode}" for p in procs if p.proc.poll() is not None]
            assert not dead, f"nodes exited while the loop should run: {dead}"
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return stamps


@pytest.mark.parametrize(
    "sigterm_to",
    [("plant_simulator", "controller"), ("observer", "reference_generator")],
    ids=["term-plant+controller", "term-observer+generator"],
)
def test_signal_stops_running_loop(ros_domain: int, tmp_path: Path, sigterm_to: tuple[str, str]) -> None:
    """SIGTERM to two nodes and SIGINT to the other two of a running loop: all stop in 2 s."""
    until_stopped = tmp_path / "until_stopped.yaml"
    until_stopped.write_text("plant_simulator:\n  ros__parameters:\n    duration: 0.0\n")
    args = ["--params-file", str(SLFM_PARAMS), "--params-file", str(until_stopped)]
    procs = [start_node(tmp_path, node, args) for node in NODES]
    with cleanup(procs):
        stamps = wait_for_samples(300, 60.0, procs)
        assert len(stamps) >= 300, f"only {len(stamps)} samples in 60 s:\n" + "\n".join(
            p.output() for p in procs
        )
        # Sim time advances one 1 ms sample at a time (a sample the simulator re-sends after
        # its lockstep timeout arrives twice).
        assert np.all(np.diff(stamps) >= 0), "sim time went backwards"
        assert np.all(np.diff(np.unique(stamps)) == 1_000_000), "sim time skipped samples"
        for p in procs:
            assert p.proc.poll() is None, f"{p.name} exited:\n{p.output()}"

        sent = time.monotonic()
        for p in procs:
            p.proc.send_signal(signal.SIGTERM if p.name in sigterm_to else signal.SIGINT)
        results = exit_times(procs, sent)
        for p in procs:
            code, elapsed = results[p.name]
            sig = "SIGTERM" if p.name in sigterm_to else "SIGINT"
            assert code is not None, f"{p.name} still running {elapsed:.0f} s after {sig}"
            assert code in SIGNAL_EXITS, f"{p.name}: status {code} after {sig}:\n{p.output()}"
            no_traceback(p)
        slow = {name: round(t, 2) for name, (_, t) in results.items() if t > STOP_WITHIN}
        assert not slow, f"seconds from the signal to the exit beyond {STOP_WITHIN} s: {slow}"
        assert "peers found, starting the run" in procs[0].output()


# ---------------------------------------------------------------- 5. bad configuration
def start_all(folder: Path, ros_args: Sequence[str], tag: str) -> list[NodeProcess]:
    return [start_node(folder, node, ros_args, tag) for node in NODES]


def finish_all(procs: list[NodeProcess], timeout: float = 60.0) -> None:
    for p in procs:
        code, elapsed = p.wait(timeout)
        assert code is not None, f"{p.name} still running after {elapsed:.0f} s:\n{p.output()}"


@pytest.mark.parametrize(
    ("override", "culprit"),
    [
        ("scenario:=no_such_scenario", "no_such_scenario"),
        ("controller:=no_such_controller", "no_such_controller"),
    ],
    ids=["scenario", "controller"],
)
def test_bad_scenario_or_controller_exits_2_with_one_line(
    ros_domain: int, tmp_path: Path, override: str, culprit: str
) -> None:
    procs = start_all(tmp_path, ["--params-file", str(SLFM_PARAMS), "-p", override], "bad")
    with cleanup(procs):
        finish_all(procs)
    for p in procs:
        assert p.proc.returncode == 2, f"{p.name}: status {p.proc.returncode}:\n{p.output()}"
        no_traceback(p)
        lines = p.lines()
        assert len(lines) == 1, f"{p.name} printed {len(lines)} lines:\n{p.output()}"
        assert culprit in lines[0], lines[0]


def malformed_params(folder: Path) -> Path:
    path = folder / "malformed.yaml"
    path.write_text("/**:\n  ros__parameters:\n    scenario: slfm\n    rate_hz: [1000.0\n")
    return path


def test_malformed_params_file_fails_cleanly(ros_domain: int, tmp_path: Path) -> None:
    """Status 2, no traceback, one line of output: the node's own, naming the file."""
    bad = malformed_params(tmp_path)
    procs = start_all(tmp_path, ["--params-file", str(bad)], "yaml")
    with cleanup(procs):
        finish_all(procs)
    for p in procs:
        assert p.proc.returncode == 2, f"{p.name}: status {p.proc.returncode}:\n{p.output()}"
        no_traceback(p)
        lines = p.lines()
        assert len(lines) == 1, f"{p.name} printed {len(lines)} lines:\n{p.output()}"
        assert lines[0].startswith("[egeso_smc_ros]"), lines[0]
        assert str(bad) in lines[0], lines[0]


@pytest.mark.parametrize("override", ["rate_hz:=-5.0", "scenario:=5"], ids=["out-of-range", "wrong-type"])
def test_rejected_parameter_exits_2_with_one_line(ros_domain: int, tmp_path: Path, override: str) -> None:
    """A value rclpy refuses (outside the range, wrong type): status 2, one line naming it."""
    procs = start_all(tmp_path, ["--params-file", str(SLFM_PARAMS), "-p", override], "param")
    with cleanup(procs):
        finish_all(procs)
    name = override.split(":=")[0]
    for p in procs:
        assert p.proc.returncode == 2, f"{p.name}: status {p.proc.returncode}:\n{p.output()}"
        no_traceback(p)
        lines = p.lines()
        assert len(lines) == 1, f"{p.name} printed {len(lines)} lines:\n{p.output()}"
        assert lines[0].startswith("[egeso_smc_ros] parameter"), lines[0]
        assert name in lines[0], lines[0]
