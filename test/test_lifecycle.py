"""The hardware bridge under a lifecycle manager: cycles with the driver at 500 Hz, commands
flowing, and requests the state does not allow (test/lifecycle_manager.py says what is judged).

Before the fix, a request by id that the state did not have ended the bridge (status 1), and a
cleanup while the driver published crashed it in 2 of 5 cycles (SIGSEGV or status 1)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from lifecycle_manager import INVALID, run_cycles
from ros_harness import Probe, probe_node

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.slow, pytest.mark.ros]


@pytest.fixture
def probe(ros_domain: int) -> Iterator[Probe]:
    with probe_node("lifecycle_manager") as p:
        yield p


def test_bridge_outlives_cycles_and_wrong_requests_with_0_V_outside_active(
    probe: Probe, tmp_path: Path
) -> None:
    report = run_cycles(tmp_path, 8, probe)
    assert report.crashed is None, report.crashed
    assert report.cycles == 8 and report.exit_status == 0, report
    assert not report.failed_transitions, report.failed_transitions
    assert not report.wrongly_accepted, report.wrongly_accepted
    assert report.refused_as_expected == 8 * sum(map(len, INVALID.values()))  # the state unchanged
    assert report.voltages_seen > 8 * 40, report.voltages_seen  # the driver was being driven
    assert not report.nonzero_outside_active, report.nonzero_outside_active[:10]
