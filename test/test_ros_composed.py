"""Composition: several nodes in one process, the same nodes as when each runs alone.

Truths: the core's sampled simulation (a lockstep run equals it exactly in every process
layout), the ROS graph seen from this process (node names and namespaces), the operating system
(exit statuses and times, output without tracebacks) and the bag on disk.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from test_ros_loop import (
    SLFM_PARAMS,
    STOP_WITHIN,
    TOL,
    cleanup,
    core_sampled,
    exit_times,
    no_traceback,
    start,
)

from egeso_smc_ros.runs import closed_loop
from egeso_smc_ros.runs.bag import read_bag

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.slow, pytest.mark.ros]

LOOP = ("plant_simulator", "observer", "controller", "reference_generator")


def composed(folder: Path, nodes: tuple[str, ...], ros_args: list[str], tag: str = "composed"):
    return start(folder, tag, ["egeso_smc_ros.nodes.composed", *nodes, "--ros-args", *ros_args])


def graph_nodes(timeout: float, wanted: set[tuple[str, str]]) -> set[tuple[str, str]]:
    """(name, namespace) of the nodes in the domain, once ``wanted`` are all there (or timeout)."""
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = Node("composed_test_probe", context=context, start_parameter_services=False)
    try:
        end = time.monotonic() + timeout
        seen: set[tuple[str, str]] = set()
        while time.monotonic() < end:
            seen = set(node.get_node_names_and_namespaces())
            if wanted <= seen:
                break
            time.sleep(0.1)
        return seen
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize("layout", ["composed", "separate"])
def test_every_layout_with_recorder_equals_core(ros_domain: int, tmp_path: Path, layout: str) -> None:
    """The run read back from the bag equals the core's sampled loop, sample by sample, whatever
    the process layout (single, the default, is tested by test_ros_loop and the CLI test)."""
    duration = 1.0
    ref = core_sampled("slfm", "proposed", duration)
    bag = tmp_path / "bag"
    run = closed_loop.run_closed_loop(
        "slfm", "proposed", "lockstep", duration, bag=bag, layout=layout, log_dir=tmp_path
    )
    np.testing.assert_array_equal(run.t, ref.t)
    np.testing.assert_allclose(run.x, ref.x, rtol=0, atol=TOL)
    np.testing.assert_allclose(run.u, ref.u, rtol=0, atol=TOL)
    np.testing.assert_allclose(run.r, ref.r, rtol=0, atol=TOL)
    assert all(code == 0 for code in run.exit_codes.values()), run.exit_codes
    assert len(run.exit_codes) == len(closed_loop.process_groups(layout, True))


def test_node_targeted_arguments_reach_one_node_of_the_process(ros_domain: int, tmp_path: Path) -> None:
    """``-r observer:__ns:=/elsewhere`` moves the observer alone; the simulator, seeing no
    subscriber of its measurement, waits for peers; SIGTERM stops the process in 2 s, status 0."""
    p = composed(tmp_path, LOOP, ["--params-file", str(SLFM_PARAMS), "-r", "observer:__ns:=/elsewhere"])
    with cleanup([p]):
        wanted = {
            ("plant_simulator", "/"),
            ("controller", "/"),
            ("reference_generator", "/"),
            ("observer", "/elsewhere"),
        }
        seen = graph_nodes(30.0, wanted)
        assert wanted <= seen, f"graph: {sorted(seen)}\n{p.output()}"
        assert ("observer", "/") not in seen
        time.sleep(1.0)
        assert p.proc.poll() is None, p.output()
        assert "waiting for peers" in p.output() and "peers found" not in p.output(), p.output()
        sent = time.monotonic()
        p.proc.send_signal(signal.SIGTERM)
        code, elapsed = exit_times([p], sent)[p.name]
    assert code == 0, f"status {code}:\n{p.output()}"
    assert elapsed <= STOP_WITHIN, f"{elapsed:.2f} s from SIGTERM to exit"
    no_traceback(p)


def test_run_of_a_duration_ends_the_process_when_asked(ros_domain: int, tmp_path: Path) -> None:
    """``exit_when_finished`` (what the launch file sets for a run with a duration): the
    composed loop stops by itself once the run is complete, status 0."""
    args = ["--params-file", str(SLFM_PARAMS)]
    args += ["-p", "plant_simulator:duration:=0.5", "-p", "plant_simulator:exit_when_finished:=true"]
    p = composed(tmp_path, LOOP, args)
    with cleanup([p]):
        code, elapsed = p.wait(60.0)
    assert code == 0, f"status {code} after {elapsed:.1f} s:\n{p.output()}"
    assert "run complete: 500 steps" in p.output(), p.output()
    no_traceback(p)


def test_recorder_in_the_loop_process_closes_its_bag_on_sigint(ros_domain: int, tmp_path: Path) -> None:
    """Loop and recorder in one process, stopped mid-run: exit 0 within the budget, the bag
    closed and consistent (every sample's measurement and ground truth, stamps 1 ms apart)."""
    bag = tmp_path / "bag"
    args = ["--params-file", str(SLFM_PARAMS), "-p", f"recorder:output:={bag}"]
    args += ["-p", "plant_simulator:required_recorders:=1"]
    p = composed(tmp_path, (*LOOP, "recorder"), args)
    with cleanup([p]):
        end = time.monotonic() + 60.0
        while not (bag / "bag.mcap").exists() or (bag / "bag.mcap").stat().st_size < 500_000:
            assert time.monotonic() < end and p.proc.poll() is None, p.output()
            time.sleep(0.05)
        sent = time.monotonic()
        p.proc.send_signal(signal.SIGINT)
        code, elapsed = exit_times([p], sent)[p.name]
    assert code == 0, f"status {code}:\n{p.output()}"
    assert elapsed <= STOP_WITHIN + 5.0, f"{elapsed:.2f} s (budget: 2 s plus the recorder's finish_timeout)"
    no_traceback(p)
    assert (bag / "metadata.yaml").is_file(), "the bag was not closed"
    contents = read_bag(bag)
    truth = [m.stamp_ns for m in contents.messages("ground_truth")]
    measured = [m.stamp_ns for m in contents.messages("measurement")]
    assert len(truth) > 100
    assert np.all(np.diff(np.unique(truth)) == 1_000_000)
    assert set(truth) == set(measured)


def test_unknown_node_exits_2_with_one_line(tmp_path: Path) -> None:
    p = composed(tmp_path, ("plant_simulator", "no_such_node"), [])
    with cleanup([p]):
        code, _ = p.wait(30.0)
    lines = p.lines()
    assert code == 2 and len(lines) == 1 and "no_such_node" in lines[0], p.output()
