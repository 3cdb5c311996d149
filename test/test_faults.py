"""Fault episodes from a bag's /diagnostics (runs/faults.py), on statuses made here: each case's
episodes are written out by hand from the sequence of reports."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from egeso_smc_ros.runs.bag import BagContents, BagMessage
from egeso_smc_ros.runs.faults import fault_episodes

BRIDGE, SIM = "egeso_smc_ros: arm1/hardware_bridge", "egeso_smc_ros: plant_simulator"


def bag(*reports: tuple[float, str, int, str]) -> BagContents:
    """One DiagnosticArray per (time [s], name, level, message), as the nodes publish them."""
    messages = []
    for t, name, level, message in reports:
        values = [SimpleNamespace(key="refused_commands", value=str(int(t)))]
        status = SimpleNamespace(name=name, level=bytes([level]), message=message, values=values)
        ns = round(t * 1e9)
        messages.append(BagMessage(ns, ns, SimpleNamespace(status=[status])))
    return BagContents(Path("bag"), {"/diagnostics": messages})


def test_a_fault_lasts_from_its_first_report_to_the_first_that_says_otherwise() -> None:
    contents = bag(
        (1.0, BRIDGE, 0, "forwarding"),
        (2.0, BRIDGE, 2, "e-stop engaged"),
        (3.0, BRIDGE, 2, "e-stop engaged"),
        (3.5, SIM, 1, "command timeout: holding 0 V"),
        (4.0, BRIDGE, 2, "refused commands from /controller_2"),
        (5.0, BRIDGE, 0, "forwarding"),
        (6.0, SIM, 1, "command timeout: holding 0 V"),
    )
    got = [(e.node, e.level, e.message, e.start_s, e.end_s, e.reports) for e in fault_episodes(contents, 0)]
    assert got == [
        (BRIDGE, "ERROR", "e-stop engaged", 2.0, 4.0, 2),
        (SIM, "WARN", "command timeout: holding 0 V", 3.5, None, 2),
        (BRIDGE, "ERROR", "refused commands from /controller_2", 4.0, 5.0, 1),
    ]
    assert fault_episodes(contents, 0)[-1].values == {"refused_commands": "4"}  # its last report


def test_times_count_from_the_run_start_and_a_level_change_is_a_new_episode() -> None:
    contents = bag((10.0, SIM, 1, "late samples"), (11.0, SIM, 2, "late samples"), (12.0, SIM, 0, "running"))
    episodes = fault_episodes(contents, round(9.5e9))
    assert [(e.level, e.start_s, e.end_s) for e in episodes] == [("WARN", 0.5, 1.5), ("ERROR", 1.5, 2.5)]
    assert fault_episodes(contents)[0].start_s == 0.0  # default origin: the first report


def test_a_run_without_faults_or_diagnostics_has_none() -> None:
    assert fault_episodes(bag((1.0, SIM, 0, "running"), (2.0, BRIDGE, 0, "forwarding"))) == []
    assert fault_episodes(BagContents(Path("bag"))) == []
