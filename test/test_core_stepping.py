"""The simulator's stepping, without ROS: what a lockstep sample waits for, and real-time periods.

Truths: the protocol itself (a sample steps exactly once, on its own command and w, whatever
the order they come in), and arithmetic on the wall clock (periods covered by a tick).
"""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.sampled import LockstepInputs, PeriodClock

MS = 1_000_000


@pytest.mark.parametrize("order", list(itertools.permutations(["command", "w", "w_next"])))
def test_sample_steps_once_both_inputs_are_in_whatever_the_order(order: tuple[str, ...]) -> None:
    inputs = LockstepInputs(needs_disturbance=True)
    inputs.expect(5 * MS)
    offers = {
        "command": lambda: inputs.offer_command(5 * MS, 1.5),
        "w": lambda: inputs.offer_disturbance(5 * MS, 0.25),
        "w_next": lambda: inputs.offer_disturbance(6 * MS, 0.75),  # ahead of its sample: kept
    }
    taken = []
    for name in order:
        assert offers[name]()
        taken.append(inputs.take())
    complete = [t for t in taken if t is not None]
    assert complete == [(1.5, 0.25)]
    assert inputs.take() is None  # once only
    inputs.expect(6 * MS)
    assert inputs.waiting_for() == "command"
    assert inputs.offer_command(6 * MS, -2.0)
    assert inputs.take() == (-2.0, 0.75)


def test_stale_duplicate_and_old_inputs_are_refused() -> None:
    inputs = LockstepInputs(needs_disturbance=True)
    inputs.expect(3 * MS)
    assert not inputs.offer_command(2 * MS, 9.0)  # answers an older sample
    assert not inputs.offer_command(4 * MS, 9.0)  # answers a sample not yet published
    assert not inputs.offer_disturbance(2 * MS, 9.0)  # w of a past sample
    assert inputs.offer_command(3 * MS, 1.0)
    assert not inputs.offer_command(3 * MS, 2.0)  # a second answer (to a re-sent sample)
    assert inputs.waiting_for() == "disturbance w"
    assert inputs.offer_disturbance(3 * MS, 0.0)
    assert inputs.take() == (1.0, 0.0)


def test_a_re_sent_sample_keeps_what_came_for_it() -> None:
    inputs = LockstepInputs(needs_disturbance=True)
    inputs.expect(MS)
    assert inputs.offer_command(MS, 4.0)
    inputs.expect(MS)  # the watchdog re-sends sample 1 ms: its command must not be lost
    assert inputs.waiting_for() == "disturbance w"
    inputs.offer_disturbance(MS, 1.0)
    assert inputs.take() == (4.0, 1.0)


def test_without_a_disturbance_topic_the_command_is_enough() -> None:
    inputs = LockstepInputs(needs_disturbance=False)
    inputs.expect(0)
    assert inputs.waiting_for() == "command"
    inputs.offer_command(0, 3.0)
    assert inputs.take() == (3.0, None)


# ---------------------------------------------------------------- real-time periods
def test_on_time_early_and_late_ticks() -> None:
    clock = PeriodClock(0.001)
    clock.start(10.0)  # first deadline 10.001
    assert clock.periods(10.0004) == 0  # more than half a period early
    assert clock.periods(10.0008) == 1  # within half a period of the deadline: on time
    assert clock.next_deadline == pytest.approx(10.002)
    assert clock.periods(10.0055) == 4  # deadlines 10.002 .. 10.005 passed: 3 without a tick
    assert clock.missed == 3
    assert clock.next_deadline == pytest.approx(10.006)


@given(st.lists(st.floats(min_value=0.0, max_value=0.02), min_size=1, max_size=200))
def test_periods_integrated_follow_the_wall_clock(gaps: list[float]) -> None:
    """Whatever the tick times, the periods integrated up to a tick t are those whose deadline
    passed by t + dt/2: simulated time never drifts from the wall clock by more than a period."""
    dt = 0.001
    clock = PeriodClock(dt)
    clock.start(0.0)
    now, total = 0.0, 0
    for gap in gaps:
        now += gap
        total += clock.periods(now)
        assert total * dt <= now + 0.5 * dt + 1e-12
        assert total * dt > now - 1.5 * dt - 1e-12
    assert clock.missed <= max(total - 1, 0) or total == 0


def test_period_must_be_positive() -> None:
    with pytest.raises(ConfigurationError, match="period"):
        PeriodClock(0.0)


def test_precomputed_observer_steps_are_the_ones_late_samples_use() -> None:
    """After ``precompute`` every gap of 1-10 whole periods (as the stamps give them) finds its
    exact step computed; the estimates equal those of an observer computing on demand."""
    from egeso_smc_ros.core import load_scenario
    from egeso_smc_ros.core.sampled import SampledObserver, elapsed_since

    sc = load_scenario("slfm")
    ready = SampledObserver(sc.build_loop("proposed").observer, None, sc.step)
    ready.precompute()
    cache = dict(ready.observer._discrete)
    on_demand = SampledObserver(sc.build_loop("proposed").observer, None, sc.step)
    stamps = [0, 1, 2, 5, 6, 16, 17]  # [ms]: late samples of 3 and 10 periods
    for k, ms in enumerate(stamps):
        gap = None if k == 0 else elapsed_since(stamps[k - 1] * MS, ms * MS, MS)
        a = ready.update(0.01 * k, 0.5, elapsed=gap)
        b = on_demand.update(0.01 * k, 0.5, elapsed=gap)
        assert a.x_hat.tolist() == b.x_hat.tolist()
    assert ready.observer._discrete.keys() == cache.keys()  # no new exponential in the run
    assert len(cache) == 10
