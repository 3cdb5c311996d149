"""What a ROS user runs, with the upstream ``ros2`` command line (test/ros2_cli.py finds it).

- ``ros2 launch`` of closed_loop.launch.py in each layout (one process or one per node, lockstep
  or real time) with ``bag:=`` and ``duration:=``: the launch ends by itself with status 0 and
  its bag holds every sample of every per-sample topic, no fault, and in lockstep the core's run.
- Two namespaced lockstep arms launched side by side: each bag equals its controller's core run,
  each arm on its own ``<namespace>/clock`` (a shared /clock would interleave two sim times).
- ``ros2 lifecycle set`` through a cycle of the hardware bridge with the fake driver at 500 Hz
  and commands flowing, with every kind of wrong request by ``ros2 service call .../change_state``
  (each kind at least once): the bridge lives, refuses them, and the driver gets only 0 V outside
  active (test/lifecycle_manager.py; test_lifecycle.py runs 8 cycles by the services directly).
- ``ros2 param set`` of a gain the controller must refuse: the reason reaches the user, the
  value stays.
- ``ros2 security create_keystore`` and ``generate_artifacts`` with the installed policy: an
  enclave with its keys and signed permissions for every enclave the policy names.

Truths: the core's sampled loop (lockstep runs are bit-for-bit its run up to 1e-9), the
scenario's sample count, the policy file read here with ElementTree.
"""

from __future__ import annotations

import os
import signal
import subprocess
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from lifecycle_manager import INVALID, run_cycles
from ros2_cli import Ros2Cli, Ros2Processes, while_spinning
from ros_harness import ROOT, Probe, probe_node
from test_ros_loop import TOL, core_sampled

from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.runs.analysis import analyze_bag
from egeso_smc_ros.runs.bag import BagContents, read_bag

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.slow, pytest.mark.ros, pytest.mark.cli]

LAUNCH = ("launch", "egeso_smc_ros", "closed_loop.launch.py")
DURATION = 2.0
#: Topics with one message per sample in every layout.
PER_SAMPLE = ("ground_truth", "measurement", "estimate", "command", "controller_state", "joint_states")


@pytest.fixture(scope="module")
def cli(ros_domain: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Ros2Cli]:
    cli = Ros2Cli(tmp_path_factory.mktemp("colcon"))
    try:
        yield cli
    finally:
        cli.run("daemon", "stop", timeout=30)  # `ros2 lifecycle set` may have started one


@pytest.fixture
def probe(cli: Ros2Cli) -> Iterator[Probe]:
    with probe_node("cli_probe") as p:
        yield p


def launch(cli: Ros2Cli, folder: Path, name: str, *arguments: str, within: float = 180.0) -> str:
    """``ros2 launch`` to its end; its output (fails on a non-zero status or a traceback)."""
    log = folder / f"{name}.log"
    proc = cli.start(*LAUNCH, *arguments, log=log)
    try:
        code = proc.wait(timeout=within)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        tail = log.read_text(errors="replace")[-3000:]
        raise AssertionError(f"ros2 launch {name} still running after {within} s:\n{tail}") from None
    out = log.read_text(errors="replace")
    assert code == 0, f"ros2 launch {name}: status {code}\n{out[-3000:]}"
    assert "Traceback" not in out, out[-3000:]
    return out


def last_status(contents: BagContents, role: str) -> dict[str, str]:
    """The key-values of the last /diagnostics status of ``role`` in a bag."""
    values: dict[str, str] = {}
    for message in contents.messages("diagnostics"):
        for status in message.msg.status:
            if status.name.endswith(f"/{role}") or status.name == f"egeso_smc_ros: {role}":
                values = {kv.key: kv.value for kv in status.values}
    assert values, f"no {role} status in the bag"
    return values


def patient_watchdog(folder: Path, command_timeout: float = 0.5) -> Path:
    """config/ros/slfm.yaml with the simulator's ``command_timeout`` at ``command_timeout`` s."""
    import yaml

    params = yaml.safe_load((ROOT / "config/ros/slfm.yaml").read_text())
    params["/**/plant_simulator"]["ros__parameters"]["command_timeout"] = command_timeout
    path = folder / "slfm_patient_watchdog.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def samples_of(scenario: str, duration: float) -> int:
    return round(duration / load_scenario(scenario).step) + 1


@pytest.mark.parametrize(
    ("timing", "composed"),
    [("lockstep", "true"), ("lockstep", "false"), ("realtime", "true"), ("realtime", "false")],
    ids=["lockstep-composed", "lockstep-separate", "realtime-composed", "realtime-separate"],
)
def test_ros2_launch_ends_by_itself_with_a_complete_bag_and_no_fault(
    cli: Ros2Cli, tmp_path: Path, timing: str, composed: str
) -> None:
    bag = tmp_path / "bag"
    args = [f"timing:={timing}", f"composed:={composed}", f"duration:={DURATION}", f"bag:={bag}"]
    if timing == "realtime" and composed == "false":
        # A process a node: commands cross processes on DDS's receive threads, which run at
        # normal priority, so a busy neighbour (a test beside this one) can hold one past the
        # shipped 50 ms watchdog (seen once: a timeout 0.06 s into the run). What this test is
        # about is the launch ending with a complete, clean bag: here the watchdog is there for a
        # dead peer, not for the neighbours (bench/bench_introspection.py measures those).
        args.append(f"params_file:={patient_watchdog(tmp_path)}")
    log = launch(cli, tmp_path, "launch", *args)
    contents = read_bag(bag)
    n = samples_of("slfm", DURATION)
    simulator = last_status(contents, "plant_simulator")
    assert simulator["finished"] == "True", simulator
    if timing == "lockstep":
        # Every sample once; a sample the simulator sent again (its lockstep watchdog: no
        # command after 1 s, e.g. a controller that matched the observer late) is in twice.
        resent = log.count("re-sending the sample")
        counts = {topic: len({m.stamp_ns for m in contents.messages(topic)}) for topic in PER_SAMPLE}
        assert counts == dict.fromkeys(PER_SAMPLE, n), counts
        assert len(contents.messages("measurement")) <= n + resent, (
            len(contents.messages("measurement")),
            resent,
        )
        missed = 0
    else:
        # Real time on a busy machine may miss periods (the plant integrates through them and
        # publishes the next): published + missed = n, each in the bag. The observer and the
        # controller answer the latest sample (they may skip one under load): each of their
        # messages answers a sample, once, in order, and the bag holds at least as many as their
        # last report (<= 1 s before the end) said they had published.
        missed = int(simulator["missed_periods"])
        assert int(simulator["published ground_truth"]) == n - missed, simulator
        stamps = {topic: [m.stamp_ns for m in contents.messages(topic)] for topic in PER_SAMPLE}
        for topic in ("ground_truth", "joint_states"):
            assert stamps[topic] == stamps["measurement"], topic
        assert len(stamps["measurement"]) == n - missed
        samples = set(stamps["measurement"])
        for topic, role in (
            ("estimate", "observer"),
            ("command", "controller"),
            ("controller_state", "controller"),
        ):
            got = stamps[topic]
            assert set(got) <= samples and got == sorted(set(got)), topic
            reported = int(last_status(contents, role)[f"published {topic}"])
            assert reported > 0 and len(got) >= reported, (topic, len(got), reported)
    analysed = analyze_bag(bag)
    assert analysed.timing == timing and not analysed.truncated
    gaps = sum(int(note.split()[0]) for note in analysed.notes if "missing samples" in note)
    # Periods missed after the last sample (or before the first) leave no gap between stamps.
    assert gaps <= missed, analysed.notes
    assert analysed.faults == [], [f"{f.node}: {f.message}" for f in analysed.faults]
    if timing == "lockstep":
        ref = core_sampled("slfm", "proposed", DURATION)
        np.testing.assert_array_equal(analysed.run.t, ref.t)
        np.testing.assert_allclose(analysed.run.x, ref.x, rtol=0, atol=TOL)
        np.testing.assert_allclose(analysed.run.u, ref.u, rtol=0, atol=TOL)
        assert len({m.stamp_ns for m in contents.messages("/clock")}) == n


def test_two_namespaced_arms_through_the_launch_file_each_run_their_own_core_loop(
    cli: Ros2Cli, tmp_path: Path
) -> None:
    arms = {"arm1": "proposed", "arm2": "gesobc"}
    procs = {}
    for arm, controller in arms.items():
        args = [f"namespace:={arm}", f"controller:={controller}", f"duration:={DURATION}"]
        args.append(f"bag:={tmp_path / arm}")
        procs[arm] = cli.start(*LAUNCH, *args, log=tmp_path / f"{arm}.log")
    for arm, proc in procs.items():
        code = proc.wait(timeout=180)
        assert code == 0, (arm, (tmp_path / f"{arm}.log").read_text()[-3000:])
    n = samples_of("slfm", DURATION)
    for arm, controller in arms.items():
        contents = read_bag(tmp_path / arm)
        assert "/clock" not in contents.topics, sorted(contents.topics)
        assert len({m.stamp_ns for m in contents.topics[f"/{arm}/clock"]}) == n  # once each (a re-send twice)
        analysed = analyze_bag(tmp_path / arm)
        assert analysed.controller == controller
        ref = core_sampled("slfm", controller, DURATION)
        np.testing.assert_array_equal(analysed.run.t, ref.t)
        np.testing.assert_allclose(analysed.run.x, ref.x, rtol=0, atol=TOL)
        np.testing.assert_allclose(analysed.run.u, ref.u, rtol=0, atol=TOL)
        own = [f for f in analysed.faults if f.node.startswith(f"egeso_smc_ros: {arm}/")]
        assert own == [], [f"{f.node}: {f.message}" for f in own]


class CliManager:
    """The lifecycle manager of a user at a terminal: ``ros2 lifecycle set`` for the cycle's
    steps, ``ros2 service call .../change_state`` for the requests the state does not have
    (``ros2 lifecycle set`` refuses those itself, before the node sees them)."""

    LABELS: ClassVar[dict[int, str]] = {1: "configure", 2: "cleanup", 3: "activate", 4: "deactivate"}

    def __init__(self, cli: Ros2Cli, probe: Probe, folder: Path) -> None:
        self.cli, self.probe, self.folder, self.calls = cli, probe, folder, 0

    def _ros2(self, *args: str) -> str:
        self.calls += 1
        log = self.folder / f"ros2.{self.calls}.log"
        code = while_spinning(self.cli.start(*args, log=log), self.probe.spin_for, 60.0)
        return f"status {code}: {log.read_text(errors='replace').strip()}"

    def wait(self) -> None:
        """Until ``ros2 lifecycle nodes`` lists the bridge (its process is still starting)."""
        for _ in range(10):
            out = self._ros2("lifecycle", "nodes")
            if "/hardware_bridge" in out:
                return
            self.probe.spin_for(1.0)
        raise AssertionError(f"ros2 lifecycle nodes never listed /hardware_bridge: {out}")

    def transition(self, transition_id: int) -> bool:
        out = self._ros2("lifecycle", "set", "/hardware_bridge", self.LABELS[transition_id])
        return out.startswith("status 0") and "Transitioning successful" in out

    def request(self, transition_id: int) -> bool:
        request = f"{{transition: {{id: {transition_id}}}}}"
        out = self._ros2(
            "service", "call", "/hardware_bridge/change_state", "lifecycle_msgs/srv/ChangeState", request
        )
        assert "success=" in out, out
        return "success=True" in out


def test_ros2_lifecycle_cycles_the_bridge_with_wrong_requests_and_0_V_outside_active(
    cli: Ros2Cli, probe: Probe, tmp_path: Path
) -> None:
    # Every wrong-request kind (7) in the one cycle; each ros2 call is a process of its own (2-6 s
    # each here, with the bridge and the driver at 500 Hz beside it), so one cycle (was 10 with
    # one wrong request each: 3 min); test_lifecycle.py runs 8 cycles of every kind by the
    # services, bench/soak_lifecycle.py 100.
    cycles, wrong = 1, len([i for ids in INVALID.values() for i in ids])
    manager = CliManager(cli, probe, tmp_path)
    report = run_cycles(
        tmp_path, cycles, probe, manager, lambda folder: Ros2Processes(folder, cli), invalid_per_cycle=wrong
    )
    assert report.crashed is None, report.crashed
    assert report.cycles == cycles and report.exit_status == 0, report
    assert not report.failed_transitions, report.failed_transitions
    assert not report.wrongly_accepted, report.wrongly_accepted
    assert report.wrong_requests == wrong * cycles and report.refused_as_expected == wrong * cycles
    assert report.wrong_requests >= sum(map(len, INVALID.values()))  # each kind at least once
    assert report.voltages_seen > cycles * 40, report.voltages_seen
    assert not report.nonzero_outside_active, report.nonzero_outside_active[:10]


def test_ros2_lifecycle_set_names_the_transitions_a_state_has(cli: Ros2Cli, tmp_path: Path) -> None:
    with Ros2Processes(tmp_path, cli) as procs:
        procs.start_node("hardware_bridge", ["-p", "autostart:=false"])
        nodes = cli.run("lifecycle", "nodes")
        for _ in range(10):
            if "/hardware_bridge" in nodes.stdout:
                break
            nodes = cli.run("lifecycle", "nodes")
        out = cli.run("lifecycle", "set", "/hardware_bridge", "activate")
        assert out.returncode == 1 and "Unknown transition requested" in out.stdout + out.stderr, out
        assert "configure [1]" in out.stdout + out.stderr
        assert cli.run("lifecycle", "get", "/hardware_bridge").stdout.startswith("unconfigured")
        procs.check_alive()


def test_ros2_param_set_of_a_gain_the_design_refuses_says_why_and_keeps_the_old_value(
    cli: Ros2Cli, tmp_path: Path
) -> None:
    with Ros2Processes(tmp_path, cli) as procs:
        procs.start_node("controller", ["--params-file", "config/ros/slfm.yaml"])
        before = cli.run("param", "get", "/controller", "k_s")
        for _ in range(10):
            if before.returncode == 0:
                break
            before = cli.run("param", "get", "/controller", "k_s")
        assert before.stdout.startswith("Double value is:"), before
        out = cli.run("param", "set", "/controller", "c", "[-1.0, 1.0, 1.0]")
        assert "Setting parameter failed: refused: surface.c" in out.stdout + out.stderr, out
        out = cli.run("param", "set", "/controller", "k_s", "-5.0")
        assert "Setting parameter failed" in out.stdout + out.stderr and "k_s" in out.stdout + out.stderr, out
        assert cli.run("param", "get", "/controller", "k_s").stdout == before.stdout
        procs.check_alive()
    assert "parameter update refused: surface.c" in procs.log("controller")


def test_ros2_security_generates_every_enclave_of_the_installed_policy(cli: Ros2Cli, tmp_path: Path) -> None:
    prefix = cli.run("pkg", "prefix", "egeso_smc_ros").stdout.strip()
    policy = Path(prefix) / "share" / "egeso_smc_ros" / "config" / "security" / "policy.xml"
    assert policy.is_file(), policy
    enclaves = [e.get("path") for e in ET.parse(policy).getroot().iter("enclave")]
    assert len(enclaves) == 6 and all(enclaves), enclaves
    keystore = tmp_path / "keystore"
    out = cli.run("security", "create_keystore", str(keystore))
    assert out.returncode == 0, out
    out = cli.run("security", "generate_artifacts", "-k", str(keystore), "-p", str(policy))
    assert out.returncode == 0, out
    for enclave in enclaves:
        folder = keystore / "enclaves" / enclave.strip("/")
        files = {p.name for p in folder.iterdir()} if folder.is_dir() else set()
        wanted = {"cert.pem", "key.pem", "permissions.p7s", "governance.p7s", "identity_ca.cert.pem"}
        assert wanted <= files, (enclave, sorted(files), out.stdout[-2000:], out.stderr[-2000:])


def test_ros2_launch_asking_for_a_missing_robot_state_publisher_fails_at_once_in_one_line(
    cli: Ros2Cli, tmp_path: Path
) -> None:
    """Where robot_state_publisher is installed (a full ROS), the launch starts it; where it is not
    (the kit), the launch must end before any node starts, saying what to install."""
    installed = cli.run("pkg", "prefix", "robot_state_publisher").returncode == 0
    if installed:
        pytest.skip("robot_state_publisher is installed here: nothing is missing")
    proc = cli.start(*LAUNCH, "robot_state_publisher:=true", "duration:=1.0", log=tmp_path / "rsp.log")
    code = proc.wait(timeout=60)
    out = (tmp_path / "rsp.log").read_text(errors="replace")
    assert code != 0, out
    assert "the package robot_state_publisher is not installed: install it" in out, out
    assert "process started" not in out, out  # nothing was started
