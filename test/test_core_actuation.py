"""core/actuation.py: commands released a constant number of samples after the one they answer.

The truth is the rule itself, replayed on a timeline: sample j arrives at time j (periods), the
command answering it at j + latency_j. A command whose latency is under ``delay`` periods is
released exactly when sample j + delay arrives; a later one at its own arrival, counted late;
with delay 0 every command at its arrival.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from egeso_smc_ros.core.actuation import ActuationDelay
from egeso_smc_ros.core.errors import ConfigurationError

PERIOD_NS = 1_000_000


def replay(delay: int, latencies: list[float]) -> tuple[dict[int, float], int]:
    """Release time (in periods) of each sample's command, and the late count."""
    events: list[tuple[float, int, str, int]] = []  # (time, order, kind, sample); samples first on ties
    n = len(latencies)
    for j in range(n + delay + 3):
        events.append((float(j), 0, "sample", j))
    for j, lat in enumerate(latencies):
        events.append((j + lat, 1, "command", j))
    events.sort()
    schedule = ActuationDelay(delay)
    released: dict[int, float] = {}
    for time, _, kind, j in events:
        if kind == "sample":
            due = schedule.on_sample(j * PERIOD_NS)
            if due is not None:
                released[round(due[1])] = time
        elif schedule.on_command(j * PERIOD_NS, time, float(j)):
            released[j] = time
    return released, schedule.late


latency = st.floats(min_value=0.01, max_value=3.5, allow_nan=False).filter(lambda x: x % 1.0 != 0.0)


@given(delay=st.integers(0, 3), latencies=st.lists(latency, min_size=1, max_size=40))
def test_release_follows_the_rule(delay: int, latencies: list[float]) -> None:
    released, late = replay(delay, latencies)
    expected_late = 0
    for j, lat in enumerate(latencies):
        if delay == 0:
            assert released[j] == j + lat
        elif lat < delay:
            assert released[j] == j + delay  # with sample j + delay, whatever its latency
        else:
            expected_late += 1
            assert released[j] == j + lat
    assert late == expected_late


@given(delay=st.integers(1, 3), latencies=st.lists(latency, min_size=1, max_size=40))
def test_no_command_is_ever_released_early(delay: int, latencies: list[float]) -> None:
    released, _ = replay(delay, latencies)
    for j, t in released.items():
        assert t >= j + delay or t == j + latencies[j]


def test_a_lost_sample_releases_the_newest_due_command_only() -> None:
    schedule = ActuationDelay(1)
    assert schedule.on_sample(0) is None
    assert not schedule.on_command(0, 0.1, 1.0)
    assert schedule.on_sample(PERIOD_NS) == (0.1, 1.0)
    assert not schedule.on_command(PERIOD_NS, 1.1, 2.0)
    # Sample 2 lost; sample 3 arrives before the command answering it: command 1 is due (and the
    # command answering the lost sample never existed).
    assert schedule.on_sample(3 * PERIOD_NS) == (1.1, 2.0)
    assert schedule.on_sample(3 * PERIOD_NS) is None  # a repeat: time did not move
    assert schedule.pending == {}


def test_negative_delay_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="actuation_delay_samples"):
        ActuationDelay(-1)
