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

import dataclasses
import json
import math
import re
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import RecordedRun
from ros_harness import LOOP_NODES, SLFM_PARAMS, STOP_WITHIN, Processes

from egeso_smc_ros.core.metrics import performance_indices
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import SimulationResult, simulate
from egeso_smc_ros.runs import closed_loop
from egeso_smc_ros.runs.loop_run import LoopRun

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.slow, pytest.mark.ros]

NODES = LOOP_NODES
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
#: Exit statuses of a node stopped by SIGINT/SIGTERM. rclpy installs handlers for both
#: signals that shut the context down; run_node then returns 0, which is what happens here.
#: -2 / -15 (killed by the signal itself) would also be an orderly end.
SIGNAL_EXITS = (0, -signal.SIGINT, -signal.SIGTERM)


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
@dataclass(frozen=True)
class Alone:
    """What a node started alone did: still running after ALONE s (None) or its status, then its
    status and seconds from SIGINT to its exit, and its log."""

    early_exit: int | None
    code: int | None
    stop_s: float
    log: str


ALONE = 3.0  # [s] alone: a window for what must not happen (an exit, a run without peers)


@pytest.fixture(scope="module")
def alone(ros_domain: int, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Alone]:
    """The four nodes started at once, each alone in a namespace of its own (no topic of one
    reaches another; was one after the other, 3 s each), ALONE s from all being up, then SIGINT
    to all."""
    folder = tmp_path_factory.mktemp("alone")
    found: dict[str, Alone] = {}
    with Processes(folder) as procs:
        for node in NODES:
            procs.start_node(node, ["--params-file", str(SLFM_PARAMS), "-r", f"__ns:=/alone_{node}"])
        # Each up first (its first line, said once its node exists; four starting at once on two
        # cores can take seconds to import: a SIGINT then is a KeyboardInterrupt in an import).
        end = time.monotonic() + 60.0
        while not all("discovery:" in procs.log(node) for node in NODES):
            assert time.monotonic() < end, procs.tails()
            procs.check_alive()
            time.sleep(0.05)
        time.sleep(ALONE)
        early = {node: procs.procs[node].poll() for node in NODES}
        sent = time.monotonic()
        for node in NODES:
            if early[node] is None:
                procs.signal(node, signal.SIGINT)
        stops = procs.exit_times(sent)
        for node in NODES:
            code, elapsed = stops[node]
            found[node] = Alone(early[node], code, elapsed, procs.log(node))
    return found


# First in the module: no participant of an earlier run can linger in the domain yet.
@pytest.mark.parametrize("node", NODES)
def test_node_alone_waits_for_peers(alone: dict[str, Alone], node: str) -> None:
    """Alone for 3 s: still running, quiet; SIGINT then stops it within 2 s with status 0."""
    got = alone[node]
    assert got.early_exit is None, f"{node} exited alone with status {got.early_exit}:\n{got.log}"
    assert got.code == 0, f"{node}: status {got.code} {got.stop_s:.2f} s after SIGINT:\n{got.log}"
    assert got.stop_s <= STOP_WITHIN, f"{node} took {got.stop_s:.2f} s to stop after SIGINT"
    assert "Traceback" not in got.log, f"{node} printed a traceback:\n{got.log}"
    assert "ERROR" not in got.log, got.log
    if node == "plant_simulator":
        assert "waiting for peers" in got.log
        assert "peers found" not in got.log, "the simulator started a run without peers"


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
    with Processes(tmp_path) as procs:
        procs.start_module("bringup", *args)
        code, elapsed = procs.wait("bringup", RUN_TIMEOUT)
        assert code is not None, f"bringup still running after {elapsed:.0f} s:\n{procs.log('bringup')}"
    stdout = procs.log("bringup")  # stdout and stderr
    data = json.loads(out_json.read_text()) if out_json.is_file() else None

    assert code == 0, f"status {code}:\n{stdout}"
    procs.no_traceback("bringup")
    assert data is not None, "no JSON file written"
    # What it prints: a header with the sample count, the indices and the loop figures.
    assert f"{samples} samples" in stdout, stdout
    assert "bringup: warning: Proposed: smallest stability margin Jl +5.5 %" in stdout, stdout  # issue 19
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
def wait_for_samples(minimum: int, timeout: float, procs: Processes) -> list[int]:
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
            procs.check_alive()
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
    with Processes(tmp_path) as procs:
        procs.start_loop(args)
        stamps = wait_for_samples(300, 60.0, procs)
        assert len(stamps) >= 300, f"only {len(stamps)} samples in 60 s:\n{procs.tails()}"
        # Sim time advances one 1 ms sample at a time (a sample the simulator re-sends after
        # its lockstep timeout arrives twice).
        assert np.all(np.diff(stamps) >= 0), "sim time went backwards"
        assert np.all(np.diff(np.unique(stamps)) == 1_000_000), "sim time skipped samples"
        procs.check_alive()

        sent = time.monotonic()
        for node in NODES:
            procs.signal(node, signal.SIGTERM if node in sigterm_to else signal.SIGINT)
        results = procs.exit_times(sent)
        for node in NODES:
            code, elapsed = results[node]
            sig = "SIGTERM" if node in sigterm_to else "SIGINT"
            assert code is not None, f"{node} still running {elapsed:.0f} s after {sig}"
            assert code in SIGNAL_EXITS, f"{node}: status {code} after {sig}:\n{procs.log(node)}"
            procs.no_traceback(node)
        slow = {name: round(t, 2) for name, (_, t) in results.items() if t > STOP_WITHIN}
        assert not slow, f"seconds from the signal to the exit beyond {STOP_WITHIN} s: {slow}"
        assert "peers found, starting the run" in procs.log("plant_simulator")


# ---------------------------------------------------------------- 5. bad configuration
def run_all_to_exit(folder: Path, ros_args: Sequence[str], timeout: float = 60.0) -> Processes:
    """The four nodes with ``ros_args``, each expected to exit by itself within ``timeout``."""
    procs = Processes(folder)
    with procs:
        procs.start_loop(ros_args)
        for node in NODES:
            code, elapsed = procs.wait(node, timeout)
            assert code is not None, f"{node} still running after {elapsed:.0f} s:\n{procs.log(node)}"
    return procs


def exits_2_with_one_line(procs: Processes, starts: str = "", culprit: str = "") -> None:
    for node in NODES:
        code = procs.procs[node].returncode
        assert code == 2, f"{node}: status {code}:\n{procs.log(node)}"
        procs.no_traceback(node)
        lines = procs.lines(node)
        assert len(lines) == 1, f"{node} printed {len(lines)} lines:\n{procs.log(node)}"
        assert lines[0].startswith(starts) and culprit in lines[0], lines[0]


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
    procs = run_all_to_exit(tmp_path, ["--params-file", str(SLFM_PARAMS), "-p", override])
    exits_2_with_one_line(procs, culprit=culprit)


def malformed_params(folder: Path) -> Path:
    path = folder / "malformed.yaml"
    path.write_text("/**:\n  ros__parameters:\n    scenario: slfm\n    rate_hz: [1000.0\n")
    return path


def test_malformed_params_file_fails_cleanly(ros_domain: int, tmp_path: Path) -> None:
    """Status 2, no traceback, one line of output: the node's own, naming the file."""
    bad = malformed_params(tmp_path)
    procs = run_all_to_exit(tmp_path, ["--params-file", str(bad)])
    exits_2_with_one_line(procs, starts="[egeso_smc_ros]", culprit=str(bad))


@pytest.mark.parametrize("override", ["rate_hz:=-5.0", "scenario:=5"], ids=["out-of-range", "wrong-type"])
def test_rejected_parameter_exits_2_with_one_line(ros_domain: int, tmp_path: Path, override: str) -> None:
    """A value rclpy refuses (outside the range, wrong type): status 2, one line naming it."""
    procs = run_all_to_exit(tmp_path, ["--params-file", str(SLFM_PARAMS), "-p", override])
    exits_2_with_one_line(procs, starts="[egeso_smc_ros] parameter", culprit=override.split(":=")[0])


def realtime_slfm_run(tmp_path: Path, duration: float, layout: str) -> LoopRun:
    """The proposed scheme on the SLFM step in real time, recorded, in ``layout``."""
    return closed_loop.run_closed_loop(
        "slfm",
        "proposed",
        "realtime",
        duration=duration,
        timeout=RUN_TIMEOUT,
        bag=tmp_path / "bag",
        log_dir=tmp_path,
        layout=layout,
    )


# ---------------------------------------------------------------- 7. real time tracks the step
def test_realtime_loop_tracks_the_slfm_step_like_the_core(realtime_recorded_run: RecordedRun) -> None:
    """Real time at 1 kHz (wall timer, command held, late periods integrated; the loop thread on
    SCHED_FIFO 50 by default), recorded: the proposed scheme settles with no overshoot, as the
    core's sampled-data run does. Not equal sample for sample: the observer and controller step
    over the actual gaps between samples. (Dropped once when, on normal scheduling inside the
    full suite, peak |alpha| reached 2.2 x the core's; back with real-time scheduling.) Judged
    on the first 4 s of the session's shared real-time run (was a 4 s run of its own)."""
    duration = 4.0
    scenario = load_scenario("slfm")
    ref = core_sampled("slfm", "proposed", duration).summary(scenario.transient_end)
    shared = realtime_recorded_run.run
    first = shared.t <= duration + 1e-9
    res = dataclasses.replace(
        shared, t=shared.t[first], x=shared.x[first], y=shared.y[first], r=shared.r[first], u=shared.u[first]
    )
    got = res.indices(scenario.transient_end)
    print(
        f"\nreal time: settling {got['settling_time_s']:.3f} s (core {ref['settling_time_s']:.3f}), "
        f"overshoot {got['overshoot_percent']:.3f} %, peak |alpha| {got['peak_abs_x2']:.4f} rad "
        f"(core {ref['peak_abs_x2']:.4f}), missed periods {res.loop['missed']:.0f}"
    )
    logs = "".join(p.read_text() for p in realtime_recorded_run.logs.glob("*.log"))
    assert "loop thread: SCHED_FIFO 50" in logs or "refused" in logs, logs[-2000:]
    assert ref["overshoot_percent"] == 0.0  # the reference itself: no overshoot
    assert got["overshoot_percent"] < 0.5
    assert abs(got["settling_time_s"] - ref["settling_time_s"]) < 0.25
    assert abs(res.y[-1] - res.r[-1]) < 0.02 * abs(res.r[-1])
    assert got["peak_abs_x2"] < 1.5 * ref["peak_abs_x2"]
    assert got["IAE"] == pytest.approx(ref["IAE"], rel=0.1)


def test_realtime_in_separate_processes_starts_once_the_loop_can_close(
    ros_domain: int, tmp_path: Path
) -> None:
    """One process a node, real time: the controller advertises its command only with its first
    set point, so the simulator's run starts once the loop can close. Before, the run started
    while the set point was still on its way across processes and the plant held 0 V at full
    error for 0.16-0.3 s: the recorded IAE was 1.24-1.72 x the core's. Truth: the controller
    answered the run's first sample (a controller without its set point answers none), a
    command that is not 0 V reached the plant (the core's first is not 0 V), and the step
    reached."""
    from egeso_smc_ros.runs.bag import read_bag

    duration = 4.0
    ref = core_sampled("slfm", "proposed", duration)
    res = realtime_slfm_run(tmp_path, duration, "separate")
    iae = res.indices()["IAE"]
    ref_iae = ref.indices()["IAE"]
    late = res.loop["late_commands"] / res.loop["steps"]
    print(f"\nseparate, real time: IAE {iae:.4f} = {iae / ref_iae:.4f} x core; late {100 * late:.2f} %")
    # Judged by the samples the commands answer (their stamps), not by how many periods the
    # first command took to reach the plant: that is the machine's (1-5 periods on a quiet
    # machine; 88 in CI, the plant's DDS receive thread at normal priority beside another test),
    # while a run that started before its set point has no command for its first samples at all.
    bag = read_bag(tmp_path / "bag", ["measurement", "command"])
    first_sample = bag.messages("measurement")[0].stamp_ns
    answered = [m.stamp_ns for m in bag.messages("command")]
    assert answered and answered[0] == first_sample, (first_sample, answered[:5])
    assert ref.u[0] != 0.0
    first = int(np.argmax(res.u != 0.0))
    print(f"first command at sample {first}")
    assert np.any(res.u != 0.0), "no command but 0 V reached the plant"
    # Not the IAE within a few %: late commands (0.7-12 % of the periods across processes here)
    # moved it by up to 14 % in one run of eight. It tracks: the end is within 2 % of the step.
    assert abs(res.y[-1] - res.r[-1]) < 0.02 * abs(res.r[-1])


# ---------------------------------------------------------------- 7. intra-process delivery
@pytest.mark.parametrize("intra_process", [True, False], ids=["intra-process", "all-dds"])
def test_a_recorded_single_run_equals_the_core_either_way_and_says_which_way(
    ros_domain: int, tmp_path: Path, intra_process: bool
) -> None:
    """The main job's layout (one process, the recorder in it, nothing outside subscribed to the
    loop topics): with intra-process delivery nothing of the loop goes on DDS, without it all
    of it does; the bag equals the core either way."""
    from egeso_smc_ros.runs.bag import read_bag

    duration = 14.0  # long enough in wall time (a few s) for the nodes' 1 Hz statuses to come during it
    ref = core_sampled("slfm", "proposed", duration)
    bag = tmp_path / "bag"
    res = closed_loop.run_closed_loop(
        "slfm",
        "proposed",
        "lockstep",
        duration=duration,
        timeout=RUN_TIMEOUT,
        bag=bag,
        layout="single",
        loop_overrides={"intra_process": intra_process},
    )
    assert len(res.t) == len(ref.t)
    np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=TOL)
    np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=TOL)
    # The statuses come once a wall second: each node's last one sent while the run went on.
    last: dict[str, dict[str, str]] = {}
    for message in read_bag(bag, ["/diagnostics"]).messages("/diagnostics"):
        for status in message.msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if any(k.startswith("published ") and v not in ("0", "") for k, v in values.items()):
                last[status.name.rsplit(" ", 1)[-1].lstrip("/")] = values
    ways = [("plant_simulator", "measurement"), ("observer", "estimate"), ("controller", "command")]
    for node, topic in ways:
        assert node in last, f"no status of {node} during the run"
        published = int(last[node][f"published {topic}"])
        sent = int(last[node][f"sent on DDS {topic}"])
        assert published > 0, (node, published)
        assert sent == (0 if intra_process else published), (node, topic, sent, published)
