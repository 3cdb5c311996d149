"""Shared fixtures. ROS tests run in an isolated DDS domain of their own."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import pytest

_HELD = contextlib.ExitStack()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _HELD.close()


@pytest.fixture(scope="module")
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test run holds (domain_coordinator), localhost discovery only.

    Set in os.environ, so that node subprocesses and in-process rclpy contexts created inside
    the test use it; restored afterwards.
    """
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
