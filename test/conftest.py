"""Shared fixtures. ROS tests run in an isolated DDS domain of their own."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

_HELD = contextlib.ExitStack()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _HELD.close()


#: Modules that share a session-scoped run (``realtime_recorded_run``): one worker takes them all,
#: so that the run is made once.
SHARED_RUN_MODULES = frozenset({"test_ros_bag", "test_ros_loop"})


@pytest.hookimpl(tryfirst=True)  # before xdist reads the marks (``--dist loadgroup``)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """With ``pytest -n`` (pytest-xdist), a module's tests stay on one worker: its module-scoped
    fixtures (a DDS domain, a shared ROS run) are then made once, as in a serial run."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            module = item.module.__name__.rsplit(".", 1)[-1] if item.module else item.nodeid
            group = "shared_realtime_run" if module in SHARED_RUN_MODULES else module
            item.add_marker(pytest.mark.xdist_group(group))


@contextlib.contextmanager
def _own_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test run holds (domain_coordinator), localhost discovery only, in
    os.environ until the ``with`` ends (then restored)."""
    domain_coordinator = pytest.importorskip("domain_coordinator")
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    # Held until the session ends, so that no later module gets this id again: a process an
    # earlier module left behind (seen: a bridge forwarding another test's commands) cannot
    # reach a later module's nodes.
    domain = _HELD.enter_context(domain_coordinator.domain_id())
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        yield domain
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@pytest.fixture(scope="module")
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test run holds (domain_coordinator), localhost discovery only.

    Set in os.environ, so that node subprocesses and in-process rclpy contexts created inside
    the test use it; restored afterwards.
    """
    with _own_domain() as domain:
        yield domain


@dataclass(frozen=True)
class RecordedRun:
    """One finished run over ROS: what ``run_closed_loop`` returned, its bag and its logs."""

    run: Any  # runs.loop_run.LoopRun
    bag: Path
    logs: Path
    duration: float


#: [s] of the shared real-time run: long enough for the recorder's no-loss check to span many
#: times the recorded topics' late-joiner history and flush periods.
REALTIME_RUN_DURATION = 20.0


@pytest.fixture(scope="session")
def realtime_recorded_run(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    """The main job's run in real time, once for the session: SLFM step, proposed scheme, the
    five nodes in one process (``single``), recorded, ``REALTIME_RUN_DURATION`` s, in a DDS
    domain of its own. Shared by the tests that look at such a run (before, each made its own:
    60 s for test_ros_bag's no-loss count, 4 s for test_ros_loop's tracking of the step)."""
    pytest.importorskip("rclpy")
    from egeso_smc_ros.runs import closed_loop

    folder = tmp_path_factory.mktemp("realtime_run")
    bag = folder / "bag"
    with _own_domain():
        run = closed_loop.run_closed_loop(
            "slfm", "proposed", "realtime", REALTIME_RUN_DURATION, bag=bag, log_dir=folder, layout="single"
        )
    return RecordedRun(run, bag, folder, REALTIME_RUN_DURATION)
