"""Discovery kept on this computer unless asked (runs/discovery.py, and every node process).

Truths: the environment the function leaves, and what a node process started without the
variable says and runs with.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from egeso_smc_ros.runs.discovery import RANGE, keep_discovery_local


def test_unset_range_becomes_localhost_and_says_how_to_open_it() -> None:
    env: dict[str, str] = {}
    line = keep_discovery_local(env)
    assert env == {RANGE: "LOCALHOST"}
    assert "this computer only" in line and "SUBNET" in line and "ROS_STATIC_PEERS" in line


@pytest.mark.parametrize(
    "env, kept",
    [
        ({RANGE: "SUBNET"}, "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (as set)"),
        ({RANGE: "OFF"}, "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF (as set)"),
        ({"ROS_LOCALHOST_ONLY": "0"}, "ROS_LOCALHOST_ONLY=0 (as set)"),
    ],
)
def test_a_users_choice_is_kept(env: dict[str, str], kept: str) -> None:
    before = dict(env)
    assert keep_discovery_local(env).startswith(f"discovery: {kept}")
    assert env == before


def test_static_peers_are_named() -> None:
    env = {"ROS_STATIC_PEERS": "192.0.2.7"}
    assert "static peers 192.0.2.7" in keep_discovery_local(env)
    assert env[RANGE] == "LOCALHOST"


@pytest.mark.slow
@pytest.mark.ros
def test_a_node_started_without_the_variable_stays_local_and_says_so(ros_domain: int, tmp_path: Path) -> None:
    from ros_harness import Processes

    procs = Processes(tmp_path)
    procs.env = {k: v for k, v in procs.env.items() if k != RANGE}
    procs.start_node("reference_generator", ["-p", "scenario:=slfm", "-p", "timing:=realtime"])
    try:
        end = time.monotonic() + 30.0
        while "discovery:" not in procs.log("reference_generator") and time.monotonic() < end:
            procs.check_alive()
            time.sleep(0.1)
    finally:
        procs.stop()
    log = procs.log("reference_generator")
    assert "discovery: this computer only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)" in log, log
