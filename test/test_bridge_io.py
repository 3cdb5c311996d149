"""The hardware bridge's state and I/O without ROS (nodes/bridge_io.py).

Truths: the calibration's closed form (theta = sign * 2 pi / N * (counts - offset), alpha =
sign * K * (volts - offset)); the limits the parameters say (0 = off; lockstep: no watchdogs
on time); the forwarding rules (one voltage per new lockstep stamp; in real time the command
answering sample k goes out with sample k + 1; the driver never gets a voltage beyond the limit,
a non-finite one or anything but 0 V while not active); the log severity of each safety event.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

pytest.importorskip("rclpy")

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.safety import SafetyEvent
from egeso_smc_ros.nodes.bridge_io import (
    BridgeState,
    DriverCalibration,
    DriverReader,
    driver_command,
    log_events,
    safety_limits,
)
from egeso_smc_ros.nodes.diagnostics import ERROR, OK
from egeso_smc_ros.nodes.node_parameters import BridgeParameters
from egeso_smc_ros.nodes.parameters import parameter_specs

MS = 1_000_000  # [ns]


def bridge_parameters(**changes: Any) -> BridgeParameters:
    """The bridge's parameters at their declared defaults, with ``changes``."""
    defaults = {s.name: s.check(s.default_value({})) for s in parameter_specs(BridgeParameters)}
    return dataclasses.replace(BridgeParameters(**defaults), **changes)


def joint_state(names: list[str], position: list[float], **fields: list[float]) -> JointState:
    return JointState(name=names, position=position, **fields)


# ---------------------------------------------------------------- calibration and reading
def test_counts_and_volts_calibrate_to_the_closed_form() -> None:
    params = bridge_parameters(
        theta_units="counts",
        theta_counts_per_rev=4096,
        theta_offset=100.0,
        theta_sign=-1.0,
        alpha_units="volts",
        alpha_gain=0.05,
        alpha_offset=0.12,
    )
    calibration = DriverCalibration.from_parameters(params)
    theta, alpha = calibration.positions([100.0 + 1024.0, 0.12 + 2.0])
    assert theta == pytest.approx(-math.pi / 2) and alpha == pytest.approx(0.1)
    assert calibration.rates([2048.0, 1.0]) == pytest.approx((-math.pi, 0.05))  # rates: no offset


def test_without_a_deflection_sensor_alpha_is_zero() -> None:
    reader = DriverReader.from_parameters(bridge_parameters(alpha_joint=""))
    assert reader.positions(joint_state(["servo"], [0.3])) == (0.3, 0.0)


@pytest.mark.parametrize(
    ("changes", "culprit"),
    [({"theta_sign": 0.5}, "theta_sign"), ({"alpha_units": "volts", "alpha_gain": 0.0}, "alpha_gain")],
)
def test_a_calibration_that_cannot_be_is_refused_naming_the_parameter(
    changes: dict[str, Any], culprit: str
) -> None:
    with pytest.raises(ConfigurationError, match=f"parameter {culprit}"):
        DriverCalibration.from_parameters(bridge_parameters(**changes))


def test_the_reader_finds_joints_by_name_and_says_what_is_missing() -> None:
    reader = DriverReader.from_parameters(bridge_parameters(applied_voltage="driver_effort"))
    msg = joint_state(["tip", "servo"], [0.2, 0.7], velocity=[3.0, 4.0], effort=[0.0, 1.5])
    assert reader.positions(msg) == (0.7, 0.2)
    assert reader.velocities(msg) == (4.0, 3.0)
    assert reader.applied_voltage(msg, forwarded=9.0) == (1.5, False)
    bare = joint_state(["servo", "tip"], [0.1, 0.0])
    assert reader.velocities(bare) == ()
    assert reader.applied_voltage(bare, forwarded=9.0) == (9.0, True)  # no effort: the forwarded
    with pytest.raises(ValueError, match="tip"):
        reader.positions(joint_state(["servo"], [0.1]))
    forwarded = DriverReader.from_parameters(bridge_parameters(applied_voltage="forwarded"))
    assert forwarded.applied_voltage(msg, forwarded=9.0) == (9.0, False)


def test_the_driver_command_is_the_configured_message() -> None:
    assert driver_command("float64_multi_array", 2.0) == Float64MultiArray(data=[2.0])
    assert driver_command("float64", 2.0) == Float64(data=2.0)


# ---------------------------------------------------------------- limits
def test_zero_turns_a_limit_off_and_lockstep_has_no_watchdogs_on_time() -> None:
    params = bridge_parameters(slew_rate=0.0, max_theta_jump=0.0, max_alpha_jump=0.3, alpha_limit=0.0)
    limits = safety_limits(params, lockstep=False)
    assert limits.slew_rate is None and limits.alpha_limit is None
    assert limits.measurement_jump == (math.inf, 0.3)
    assert limits.command_timeout == 0.05 and limits.measurement_timeout == 0.05
    assert (limits.lower, limits.upper) == (-10.0, 10.0) and limits.theta_limits == (-1.5, 1.5)
    lockstep = safety_limits(params, lockstep=True)
    assert lockstep.command_timeout is None and lockstep.measurement_timeout is None
    assert (
        safety_limits(bridge_parameters(max_theta_jump=0.0, max_alpha_jump=0.0), False).measurement_jump
        is None
    )
    assert safety_limits(bridge_parameters(alpha_joint=""), False).alpha_limit is None


# ---------------------------------------------------------------- forwarding
def lockstep_state() -> BridgeState:
    state = BridgeState(safety_limits(bridge_parameters(), lockstep=True), lockstep=True, actuation_delay=1)
    assert state.accept_sample(0, 0.0, 0.0, 0.0)
    return state


def test_lockstep_forwards_one_voltage_per_new_command_stamp() -> None:
    state = lockstep_state()
    assert state.on_command(0, 2.0, wall=123.0) == 2.0
    assert state.on_command(0, 3.0, wall=123.0) is None  # the answer to a re-sent sample
    assert state.on_command(1 * MS, 30.0, wall=123.0) == 10.0  # saturated at the limit
    assert state.on_command(0, 1.0, wall=123.0) is None  # older
    assert state.due_with_sample(1 * MS, 0.001) is None  # lockstep holds nothing back


def test_lockstep_drops_a_sample_older_than_the_one_in_hand() -> None:
    state = lockstep_state()
    assert state.accept_sample(2 * MS, 0.002, 0.0, 0.0)
    assert not state.accept_sample(1 * MS, 0.001, 0.0, 0.0)
    assert state.measurements == 2 and state.last_sample_ns == 2 * MS
    assert state.safety_time(wall=99.0) == 0.002  # lockstep: the stamps are the time


def test_realtime_sends_the_answer_to_sample_k_with_sample_k_plus_one() -> None:
    state = BridgeState(safety_limits(bridge_parameters(), lockstep=False), lockstep=False, actuation_delay=1)
    assert state.sample_stamp(0, lambda: 42) == 42  # unstamped: the time it arrived
    assert state.sample_stamp(7, lambda: 42) == 7
    t0 = 10.0
    state.accept_sample(1 * MS, t0, 0.0, 0.0)
    assert state.due_with_sample(1 * MS, t0) is None
    assert state.on_command(1 * MS, 2.0, wall=t0 + 0.0005) is None  # held for sample k + 1
    state.accept_sample(2 * MS, t0 + 0.001, 0.0, 0.0)
    assert state.due_with_sample(2 * MS, t0 + 0.001) == 2.0
    # Late (its sample k + 1 already came): at once, counted.
    assert state.on_command(1 * MS, 3.0, wall=t0 + 0.0012) == 3.0 and state.actuation.late == 1


def test_the_driver_gets_zero_unless_active_and_never_a_value_beyond_the_limit() -> None:
    state = lockstep_state()
    assert state.driver_voltage(4.0, active=False) == 0.0
    assert state.driver_voltage(4.0, active=True) == 4.0
    assert state.driver_voltage(math.nan, active=True) == 0.0
    assert state.driver_voltage(10.5, active=True) == 0.0
    assert state.driver_voltage(-10.0, active=True) == -10.0
    assert state.forwarded == 5 and state.max_abs_forwarded == 10.0 and state.u_forwarded == -10.0
    state.reset_counters()
    assert state.forwarded == 0 and state.last_sample_ns is None


def test_a_period_without_a_forward_gets_the_safe_voltage() -> None:
    state = BridgeState(safety_limits(bridge_parameters(), lockstep=False), lockstep=False, actuation_delay=0)
    assert state.period_voltage(active=False, wall=1.0) == 0.0
    state.accept_sample(1 * MS, 1.0, 0.0, 0.0)
    state.on_command(1 * MS, 2.0, wall=1.0)
    assert state.period_voltage(active=True, wall=1.001) == 2.0
    state.driver_voltage(2.0, active=True)
    assert state.period_voltage(active=True, wall=1.001) is None  # this period had one


def test_the_estop_outlives_an_activation() -> None:
    state = lockstep_state()
    state.set_estop(wall=0.0, engaged=True)
    state.activate(wall=0.0)
    assert state.estop_engaged and state.safety.output(0.0) == 0.0
    assert state.on_command(1 * MS, 2.0, wall=0.0) == 0.0
    status = state.safety.status(0.0)
    assert status.estop and state.summary(status, None)[0] == ERROR
    assert state.report(status, active=True)["estop"] is True


def test_an_alarm_makes_the_summary_an_error() -> None:
    state = BridgeState(safety_limits(bridge_parameters(), lockstep=False), lockstep=False, actuation_delay=1)
    status = state.safety.status(0.0)  # start-up: 0 V until the first command, not a fault
    assert status.holding_zero and status.level == "ok"
    assert state.summary(status, None) == (OK, status.message)
    level, message = state.summary(status, "refused publisher /other")
    assert level == ERROR and message.startswith("refused publisher /other")


# ---------------------------------------------------------------- events
class FakeLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def error(self, message: str) -> None:
        self.lines.append(("error", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def info(self, message: str) -> None:
        self.lines.append(("info", message))


def test_each_safety_event_is_logged_once_at_its_severity() -> None:
    state = lockstep_state()
    state.safety.drain_events()
    events = [
        SafetyEvent(0.0, "fault", "estop", "latched", True),
        SafetyEvent(0.0, "fault", "command", "not latched", False),
        SafetyEvent(0.0, "refused", "reset", "refused"),
        SafetyEvent(0.0, "cleared", "command", "cleared"),
    ]
    state.safety.drain_events = lambda: list(events)  # type: ignore[method-assign]
    logger = FakeLogger()
    assert log_events(logger, state.events())
    assert logger.lines == [
        ("error", "latched"),
        ("warning", "not latched"),
        ("warning", "refused"),
        ("info", "cleared"),
    ]
    assert not log_events(FakeLogger(), [("info", "cleared", False)])
