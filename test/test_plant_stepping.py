"""The plant simulator's stepping without ROS (nodes/plant_stepping.py).

Truth: an integrator plant x' = u + w, for which RK4 with u and w held over a period is exact,
so the state after n samples is x0 + dt * sum(sat(u_k) + w_k) (a closed form); the lockstep rule
(a sample steps once its command, and w when it comes from outside, are in; a stale or second
answer never steps); the real-time period count (a tick 3.2 periods after the start covers 3);
the command watchdog (0 V once the last command is older than the timeout).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from egeso_smc_ros.core.plant import LinearPlant
from egeso_smc_ros.core.sensor import Sensor
from egeso_smc_ros.nodes.plant_stepping import PUBLISHED_KEPT, PlantStepper, Step

DT = 0.01
DT_NS = 10_000_000
LIMIT = (-5.0, 5.0)


def integrator(a: float = 0.0) -> LinearPlant:
    """x' = a x + u + w, y = x (a = 0: the integrator)."""
    return LinearPlant(A=[[a]], Bu=[[1.0]], Bf=[[1.0]], C=[[1.0]], state_names=("x",))


def stepper(**kwargs: object) -> PlantStepper:
    options: dict = {"dt": DT, "voltage_limit": LIMIT, **kwargs}
    return PlantStepper(integrator(), np.array([0.5]), **options)


def lockstep_sample(s: PlantStepper, u: float, w: float | None) -> Step:
    """Publish the current sample, answer it with u (and w) and step."""
    ns = s.begin_sample()
    assert s.inputs.offer_command(ns, u)
    if w is not None:
        assert s.inputs.offer_disturbance(ns, w)
    return s.lockstep_step()


def test_lockstep_state_is_the_closed_form_of_the_saturated_inputs() -> None:
    s = stepper()
    inputs = [(1.0, 0.0), (7.0, 0.5), (-9.0, -1.0), (2.5, 2.0)]  # 7 and -9 V saturate at +-5
    for u, w in inputs:
        assert lockstep_sample(s, u, w) is Step.STEPPED
    expected = 0.5 + DT * sum(min(max(u, LIMIT[0]), LIMIT[1]) + w for u, w in inputs)
    assert s.sim.x[0] == pytest.approx(expected, abs=1e-15)
    assert s.k == len(inputs) and s.sample_stamp_ns() == len(inputs) * DT_NS
    assert s.u_applied == 2.5 and not s.saturated


def test_saturation_is_applied_and_said() -> None:
    s = stepper(use_disturbance=False)
    assert lockstep_sample(s, 100.0, None) is Step.STEPPED
    assert s.u_applied == LIMIT[1] and s.saturated


def test_a_lockstep_sample_waits_for_both_inputs_and_steps_once() -> None:
    s = stepper()
    ns = s.begin_sample()
    assert s.lockstep_step() is Step.WAITING and s.overdue() == "command"
    assert s.inputs.offer_command(ns, 1.0)
    assert s.lockstep_step() is Step.WAITING and s.overdue() == "disturbance w"
    assert s.timeouts == 2
    assert s.inputs.offer_disturbance(ns, 0.0)
    assert s.lockstep_step() is Step.STEPPED and s.k == 1
    assert s.lockstep_step() is Step.WAITING  # its inputs were taken
    s.begin_sample()
    assert not s.inputs.offer_command(ns, 1.0)  # an answer to the sample before: stale
    assert not s.inputs.offer_disturbance(ns, 0.0)
    assert s.k == 1


def test_the_run_ends_at_its_duration_without_a_further_step() -> None:
    s = stepper(duration=3 * DT, use_disturbance=False)
    steps = [lockstep_sample(s, 1.0, None) for _ in range(4)]
    assert steps == [Step.STEPPED] * 3 + [Step.END]
    assert s.k == 3 and s.end_reached()
    assert not stepper(duration=0.0).end_reached()  # 0 = until stopped


def test_a_diverging_plant_stops_the_run_with_one_fault() -> None:
    faults: list[str] = []
    s = PlantStepper(
        integrator(a=1e300), np.array([1.0]), dt=DT, use_disturbance=False, report_fault=faults.append
    )
    with np.errstate(over="ignore", invalid="ignore"):  # the overflow is the point
        steps = [lockstep_sample(s, 0.0, None) for _ in range(3)]
    assert Step.STOPPED in steps and s.finished
    assert not np.all(np.isfinite(s.sim.x))
    s.fault("plant state left the finite range: simulation stopped")  # the same again: said once
    assert faults == ["plant state left the finite range: simulation stopped"] == s.faults
    assert s.status(0.0, realtime=False) == ("error", faults[0])


def test_realtime_covers_every_period_since_the_last_tick_with_the_command_held() -> None:
    s = stepper(command_timeout=1.0)
    s.start_realtime(100.0, start_ns=5 * 10**9)
    assert s.begin_sample() == 5 * 10**9
    assert s.due_periods(100.0 + 0.4 * DT) == 0  # early wake-up
    s.safety.on_command(100.0, 2.0)
    periods = s.due_periods(100.0 + 3.2 * DT)
    assert periods == 3 and s.period_clock.missed == 2
    assert s.run_periods(s.held_voltage(100.0 + 3.2 * DT), periods) is Step.STEPPED
    assert s.sim.x[0] == pytest.approx(0.5 + 3 * DT * 2.0, abs=1e-15)
    assert s.begin_sample() == 5 * 10**9 + 3 * DT_NS


def test_a_late_tick_past_the_end_misses_only_the_periods_of_the_run() -> None:
    """Samples 0..5 (duration 5 periods): 0 and 1 published, then a tick 9 periods late. The
    run ends within it: samples 2-5 were missed, not the 8 periods the clock counted (seen on a
    busy machine: a 0.98 s stall near the end made published + missed 2602 of 2001 samples)."""
    s = stepper(duration=5 * DT, command_timeout=1.0)
    s.start_realtime(100.0, start_ns=0)
    published = [s.begin_sample()]
    assert s.run_periods(0.0, s.due_periods(100.0 + DT)) is Step.STEPPED
    published.append(s.begin_sample())
    periods = s.due_periods(100.0 + 10.2 * DT)
    assert periods == 9 and s.period_clock.missed == 8
    assert s.run_periods(0.0, periods) is Step.END
    assert s.period_clock.missed == 4 and len(published) + s.period_clock.missed == 6
    # On time to the end: the last tick finds the end and misses nothing.
    s = stepper(duration=2 * DT, command_timeout=1.0)
    s.start_realtime(100.0, start_ns=0)
    steps = [s.run_periods(0.0, s.due_periods(100.0 + k * DT)) for k in (1, 2, 3)]
    assert steps == [Step.STEPPED, Step.STEPPED, Step.END] and s.period_clock.missed == 0


def test_realtime_holds_zero_after_the_command_timeout_and_says_so() -> None:
    s = stepper(command_timeout=0.05)
    assert s.status(0.0, realtime=True) == ("ok", "running: no command yet, holding 0 V")
    assert s.held_voltage(0.0) == 0.0 and s.timeouts == 0  # start-up is no timeout
    s.safety.on_command(1.0, 2.0)
    assert s.held_voltage(1.04) == 2.0 and s.status(1.04, True) == ("ok", "running")
    assert s.held_voltage(1.06) == 0.0 and s.timeouts == 1
    assert s.status(1.06, True) == ("warn", "command timeout: holding 0 V")


def test_the_sensor_reads_each_sample_once_and_a_resent_sample_gets_the_same_reading() -> None:
    delay = 2
    s = stepper(sensor=Sensor(delay_samples=delay), use_disturbance=False)
    true_y, measured = [], []
    for _ in range(6):
        s.begin_sample()
        true_y.append(float(s.sim.x[0]))
        measured.append(s.readings()[0])
        assert s.readings()[0] == measured[-1]  # a re-send: no second reading
        s.begin_sample()
        assert s.readings()[0] == measured[-1]
        assert s.lockstep_step() is Step.WAITING
        s.inputs.offer_command(s.sample_ns, 1.0)
        assert s.lockstep_step() is Step.STEPPED
    assert measured == [true_y[max(0, k - delay)] for k in range(6)]
    assert s.readings()[1:] == (0.0, 0.0)  # theta and alpha: SLFM only


def test_truth_is_state_disturbance_and_applied_voltage() -> None:
    s = stepper()
    lockstep_sample(s, 1.0, 0.25)
    assert s.truth() == (s.sim.x[0], 0.25, 0.25, 1.0)  # no internal term: d = w


def test_latency_of_an_answer_is_measured_once_from_its_publication() -> None:
    s = stepper()
    s.mark_published(7, 1.0)
    assert s.latency(7, 1.25) == pytest.approx(0.25)
    assert s.latency(7, 1.5) is None
    for ns in range(PUBLISHED_KEPT + 1):
        s.mark_published(100 + ns, 2.0)
    assert s.latency(100, 3.0) is None  # the oldest is forgotten
    assert math.isclose(s.latency(101, 3.0) or 0.0, 1.0)


def test_a_tick_before_the_answer_to_the_last_sample_counts_a_late_command() -> None:
    """Real time: each tick integrates the period after the sample published at the tick before;
    if the command answering that sample has not come, the period runs with an older one."""
    s = stepper(command_timeout=1.0)
    s.start_realtime(0.0, start_ns=0)
    first = s.begin_sample()
    assert s.held_voltage(0.5 * DT) == 0.0 and s.late_commands == 0  # no command yet: start-up
    s.on_command(0.2 * DT, 1.0, first)
    periods = s.due_periods(1.0 * DT)
    assert s.run_periods(s.held_voltage(1.0 * DT), periods) is Step.STEPPED and s.late_commands == 0
    s.begin_sample()  # sample 1 published; its answer comes after the next tick
    assert s.held_voltage(2.0 * DT) == 1.0 and s.late_commands == 1
    s.run_periods(1.0, s.due_periods(2.0 * DT))
    s.on_command(2.1 * DT, 3.0, DT_NS)  # the late answer to sample 1
    assert s.begin_sample() == 2 * DT_NS
    assert s.held_voltage(3.0 * DT) == 3.0 and s.late_commands == 2  # sample 2 still unanswered
