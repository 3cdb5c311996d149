"""The safety layer (core/safety.py): saturation, slew, watchdogs, soft limits, e-stop, reset.

Times are exact (the layer has no clock), so the watchdog bounds are checked to the period:
a node calls :meth:`SafetyLayer.output` once per period, and the watchdog must give 0 V within
timeout + 2 periods of the last command or measurement. The property test drives the layer with
random sequences of commands, measurements, e-stop toggles, resets and output calls, including
NaN, inf, huge values, bursts of events at one instant and irregular gaps.
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.plant import Saturation
from egeso_smc_ros.core.safety import (
    COMMAND_TIMEOUT,
    ESTOP,
    MEASUREMENT_INVALID,
    MEASUREMENT_JUMP,
    MEASUREMENT_STALE,
    NO_COMMAND,
    NO_MEASUREMENT,
    SOFT_LIMIT,
    SafetyLayer,
    SafetyLimits,
)

DT = 0.001  # [s] the period of the output calls


def run(layer: SafetyLayer, t0: float, t1: float, command: float | None = None, theta: float = 0.0) -> list:
    """Call the layer once per period over [t0, t1): optional command and a measurement each
    period, then output. Returns [(t, u)]."""
    out = []
    n = round((t1 - t0) / DT)
    for k in range(n):
        t = t0 + k * DT
        if command is not None:
            layer.on_command(t, command)
        layer.on_measurement(t, theta, 0.0)
        out.append((t, layer.output(t)))
    return out


def full_limits(**kw) -> SafetyLimits:
    base = dict(
        voltage_limit=10.0,
        command_timeout=0.05,
        measurement_timeout=0.05,
        measurement_jump=(0.2, 0.2),
        theta_limits=(-1.0, 1.0),
        alpha_limit=0.3,
    )
    return SafetyLimits(**{**base, **kw})


# ---------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    ("kwargs", "culprit"),
    [
        ({"voltage_limit": 0.0}, "voltage_limit"),
        ({"voltage_limit": float("nan")}, "voltage_limit"),
        ({"voltage_limit": (1.0, 5.0)}, "lower <= 0 <= upper"),
        ({"voltage_limit": (2.0, -2.0)}, "voltage_limit"),
        ({"slew_rate": -1.0}, "slew_rate"),
        ({"command_timeout": 0.0}, "command_timeout"),
        ({"measurement_timeout": "fast"}, "measurement_timeout"),
        ({"measurement_jump": (0.1,)}, "measurement_jump"),
        ({"measurement_jump": (0.1, 0.0)}, "measurement_jump"),
        ({"theta_limits": (1.0, -1.0)}, "theta_limits"),
        ({"alpha_limit": True}, "alpha_limit"),
    ],
)
def test_limits_refused_with_the_field_named(kwargs: dict, culprit: str) -> None:
    with pytest.raises(ConfigurationError, match=culprit.replace("(", r"\(")):
        SafetyLimits(**kwargs)


def test_saturation_is_the_core_saturation_bit_for_bit() -> None:
    """The simulator relies on this for lockstep equality with the core (difference 0.0)."""
    for lo, hi in [(-10.0, 10.0), (-40.0, 30.0), (-math.inf, math.inf)]:
        sat = Saturation(lo, hi)
        layer = SafetyLayer(SafetyLimits(voltage_limit=(lo, hi), command_timeout=None))
        for k, u in enumerate([0.1234567891234, -55.5, 29.999999999, 1e300, -1e-300, 31.0]):
            layer.on_command(k * DT, u)
            assert layer.output(k * DT) == sat(u)
            assert layer.saturated == (u != sat(u))


# ---------------------------------------------------------------- watchdogs
def test_command_watchdog_fires_within_timeout_plus_two_periods_and_is_not_latched() -> None:
    layer = SafetyLayer(full_limits())
    run(layer, 0.0, 0.5, command=3.0)
    t_last = 0.5 - DT
    after = run(layer, 0.5, 0.7)  # measurements keep coming, commands stop
    first_zero = next(t for t, u in after if u == 0.0)
    assert 0.05 < first_zero - t_last <= 0.05 + 2 * DT
    assert all(u == 3.0 for t, u in after if t < first_zero)
    assert all(u == 0.0 for t, u in after if t >= first_zero)
    status = layer.status(0.7)
    assert [f.key for f in status.active] == [COMMAND_TIMEOUT] and not status.latched
    assert status.message == "command timeout (50 ms): holding 0 V" and status.level == "warn"
    # A fresh command resumes at once: the command watchdog does not latch.
    assert run(layer, 0.7, 0.702, command=-2.0)[0][1] == -2.0
    kinds = [(e.kind, e.key) for e in layer.drain_events() if e.key == COMMAND_TIMEOUT]
    assert kinds == [("fault", COMMAND_TIMEOUT), ("cleared", COMMAND_TIMEOUT)]  # once, not per sample


def test_measurement_watchdog_latches_and_resets_only_once_fresh() -> None:
    layer = SafetyLayer(full_limits())
    run(layer, 0.0, 0.2, command=2.0)
    t_last = 0.2 - DT
    outputs = []
    for k in range(100):  # commands keep coming, measurements stop
        t = 0.2 + k * DT
        layer.on_command(t, 2.0)
        outputs.append((t, layer.output(t)))
    first_zero = next(t for t, u in outputs if u == 0.0)
    assert 0.05 < first_zero - t_last <= 0.05 + 2 * DT
    status = layer.status(0.3)
    assert [f.key for f in status.latched] == [MEASUREMENT_STALE] and status.level == "error"
    assert "measurement stale" in status.message
    accepted, reason = layer.reset(0.3)
    assert not accepted and "measurement stale" in reason
    # Measurements return: the cause clears but the fault stays latched, 0 V held.
    held = run(layer, 0.3, 0.4, command=2.0)
    assert all(u == 0.0 for _, u in held)
    accepted, reason = layer.reset(0.4)
    assert accepted and "measurement stale" in reason
    assert run(layer, 0.4, 0.401, command=2.0)[0][1] == 2.0


def test_no_output_before_first_command_and_measurement() -> None:
    layer = SafetyLayer(full_limits())
    assert layer.output(0.0) == 0.0
    layer.on_command(0.001, 5.0)
    assert layer.output(0.001) == 0.0  # no measurement yet
    layer.on_measurement(0.002, 0.0, 0.0)
    assert layer.output(0.002) == 5.0


@pytest.mark.parametrize(
    ("theta", "alpha", "key"),
    [
        (math.nan, 0.0, MEASUREMENT_INVALID),
        (0.0, math.inf, MEASUREMENT_INVALID),
        (0.5, 0.0, MEASUREMENT_JUMP),  # from 0.0: |d theta| 0.5 > 0.2
        (0.0, 0.25, MEASUREMENT_JUMP),
    ],
)
def test_bad_measurement_latches_until_clear(theta: float, alpha: float, key: str) -> None:
    layer = SafetyLayer(full_limits())
    run(layer, 0.0, 0.1, command=1.0)
    layer.on_measurement(0.1, theta, alpha)
    assert layer.output(0.1) == 0.0
    status = layer.status(0.1)
    assert [f.key for f in status.latched] == [key]
    assert not layer.reset(0.1)[0]  # the latest measurement is still the bad one
    held = run(layer, 0.101, 0.2, command=1.0)  # good measurements again
    assert all(u == 0.0 for _, u in held)
    assert layer.reset(0.2)[0]
    assert run(layer, 0.2, 0.201, command=1.0)[0][1] == 1.0


# ---------------------------------------------------------------- soft limits, e-stop
def test_soft_limit_latches_and_resets_only_when_back_inside() -> None:
    layer = SafetyLayer(full_limits(measurement_jump=None))
    run(layer, 0.0, 0.1, command=4.0, theta=0.9)
    out = run(layer, 0.1, 0.2, command=4.0, theta=1.05)
    assert all(u == 0.0 for _, u in out)
    assert layer.status(0.2).latched[0].key == SOFT_LIMIT
    accepted, reason = layer.reset(0.2)
    assert not accepted and "theta = 1.05 rad outside [-1, 1]" in reason
    # Back inside, still latched until a reset.
    assert all(u == 0.0 for _, u in run(layer, 0.2, 0.3, command=4.0, theta=0.5))
    assert layer.reset(0.3) == (True, "reset: cleared soft limit: theta = 1.05 rad outside [-1, 1]")
    assert run(layer, 0.3, 0.301, command=4.0, theta=0.5)[0][1] == 4.0
    # |alpha| too.
    layer.on_measurement(0.31, 0.5, -0.31)
    assert layer.output(0.31) == 0.0 and "|alpha| = 0.31 rad above 0.3" in layer.status(0.31).message
    events = [e for e in layer.drain_events() if e.key == SOFT_LIMIT and e.kind == "fault"]
    assert len(events) == 2  # theta once (100 samples beyond the limit), alpha once


def test_estop_wins_over_everything() -> None:
    layer = SafetyLayer(full_limits(slew_rate=1.0))  # a slow slew must not delay the e-stop
    run(layer, 0.0, 5.0, command=3.0)
    assert layer.output(5.0) == pytest.approx(3.0)
    layer.set_estop(5.0, True)
    assert layer.output(5.0) == 0.0  # at once, not ramped
    # Fresh commands, good measurements, resets: nothing gets a volt out.
    for k in range(50):
        t = 5.0 + k * DT
        layer.on_command(t, 10.0)
        layer.on_measurement(t, 0.0, 0.0)
        accepted, reason = layer.reset(t)
        assert not accepted and reason == "reset refused: e-stop engaged"
        assert layer.output(t) == 0.0
    status = layer.status(5.05)
    assert status.estop and status.latched[0].key == ESTOP and status.message.startswith("e-stop engaged")
    # Released: still 0 V until a reset; then the output ramps from 0 V under the slew limit.
    layer.set_estop(5.05, False)
    assert all(u == 0.0 for _, u in run(layer, 5.05, 5.1, command=3.0))
    assert layer.reset(5.1)[0]
    ramp = run(layer, 5.1, 5.2, command=3.0)
    assert ramp[0][1] <= 1.0 * 2 * DT and ramp[-1][1] == pytest.approx(0.1, abs=2e-3)


def test_estop_beats_a_reset_that_would_otherwise_pass() -> None:
    layer = SafetyLayer(full_limits())
    run(layer, 0.0, 0.1, command=1.0)
    layer.set_estop(0.1, True)
    layer.on_measurement(0.1, 2.0, 0.0)  # soft limit too
    layer.on_measurement(0.11, 0.0, 0.0)
    layer.on_measurement(0.12, 0.0, 0.0)
    assert layer.reset(0.12) == (False, "reset refused: e-stop engaged")
    layer.set_estop(0.13, False)
    assert layer.reset(0.13)[0]


def test_slew_rate_limits_the_ramp() -> None:
    layer = SafetyLayer(SafetyLimits(voltage_limit=10.0, slew_rate=100.0, command_timeout=None))
    out = []
    for k in range(200):
        layer.on_command(k * DT, 10.0 if k < 150 else -10.0)
        out.append(layer.output(k * DT))
    assert out[0] == 0.0
    steps = [abs(b - a) for a, b in itertools.pairwise(out)]
    assert max(steps) <= 100.0 * DT * (1 + 1e-12)
    assert out[120] == 10.0 and out[199] == pytest.approx(10.0 - 50 * 0.1)


# ---------------------------------------------------------------- property
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1e308, -1e308, 9.999, 10.0, 10.000001, -10.5, math.nan, math.inf, -math.inf]),
    st.floats(-2.0, 2.0),
)
EVENT = st.one_of(
    st.tuples(st.just("command"), VALUES),
    st.tuples(st.just("measurement"), st.tuples(VALUES, VALUES)),
    st.tuples(st.just("estop"), st.booleans()),
    st.tuples(st.just("reset"), st.none()),
    st.tuples(st.just("output"), st.none()),
)
#: A gap before each event: 0 makes bursts at one instant; long gaps trip the watchdogs.
GAP = st.one_of(st.just(0.0), st.floats(0.0, 0.002), st.floats(0.0, 0.2))


@settings(max_examples=400, deadline=None)
@given(
    events=st.lists(st.tuples(GAP, EVENT), min_size=1, max_size=200),
    limit=st.sampled_from([10.0, 5.0, (-3.0, 7.0)]),
    slew=st.sampled_from([None, 50.0, 1e4]),
)
def test_output_always_finite_within_limits_and_slew(events: list, limit: object, slew: float | None) -> None:
    limits = full_limits(voltage_limit=limit, slew_rate=slew)
    layer = SafetyLayer(limits)
    t = 0.0
    previous: tuple[float, float] | None = None
    for gap, (kind, value) in events:
        t += gap
        if kind == "command":
            layer.on_command(t, value)
        elif kind == "measurement":
            layer.on_measurement(t, *value)
        elif kind == "estop":
            layer.set_estop(t, value)
        elif kind == "reset":
            layer.reset(t)
        status = layer.status(t)
        u = layer.output(t)
        assert math.isfinite(u) and limits.lower <= u <= limits.upper, (u, status)
        if status.estop or status.latched or status.active:
            assert u == 0.0, status
        if slew is not None and previous is not None and u != 0.0:
            dt = t - previous[0]
            assert abs(u - previous[1]) <= slew * dt * (1 + 1e-9) + 1e-12, (u, previous, dt)
        previous = (t, u)


def test_waiting_for_the_first_inputs_holds_0_V_but_is_not_a_fault() -> None:
    """Start-up: 0 V until the first command and measurement, reported as waiting (level ok,
    events of kind ``waiting``); once they have come, their stopping is a fault (warn, latched)."""
    layer = SafetyLayer(full_limits())
    assert layer.output(0.0) == 0.0 and layer.output(0.3) == 0.0
    status = layer.status(0.3)
    assert {f.key for f in status.active} == {NO_COMMAND, NO_MEASUREMENT} and not status.latched
    assert status.waiting and status.holding_zero and status.level == "ok", status
    assert "no command yet" in status.message and "no measurement yet" in status.message
    events = layer.drain_events()
    assert {(e.kind, e.key) for e in events} == {("waiting", NO_COMMAND), ("waiting", NO_MEASUREMENT)}
    layer.on_measurement(0.31, 0.0)
    status = layer.status(0.31)
    assert status.waiting and status.level == "ok" and status.message == "no command yet: holding 0 V"
    run(layer, 0.31, 0.4, command=1.0)
    assert layer.status(0.4).level == "ok" and not layer.status(0.4).waiting
    run(layer, 0.4, 0.5)  # measurements go on, commands stop: a timeout, a fault
    status = layer.status(0.5)
    assert [f.key for f in status.active] == [COMMAND_TIMEOUT] and status.level == "warn"
    assert not status.waiting
