"""Parameter declaration with descriptors and ranges, and the parameters every loop node shares.

Each ``declare_*`` declares one parameter and returns its checked value, or raises a
ConfigurationError naming the parameter (the process runner turns it into one line and exit 2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node

from ..core.errors import ConfigurationError
from ..core.sampled import LOCKSTEP, REALTIME, TIMING_MODES
from ..core.scenario import Scenario, load_scenario

__all__ = ["LOCKSTEP", "REALTIME", "TIMING_MODES"]  # the loop's timings, for the nodes


def float_descriptor(
    description: str, low: float, high: float, read_only: bool = False
) -> ParameterDescriptor:
    """A double parameter with a range. Dynamic typing lets `-p k:=5` (an integer) through;
    :func:`check_float` converts and checks it."""
    return ParameterDescriptor(
        description=description,
        type=ParameterType.PARAMETER_DOUBLE,
        dynamic_typing=True,
        read_only=read_only,
        floating_point_range=[FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)],
    )


def check_float(name: str, value: Any, low: float, high: float) -> float:
    """``value`` as a float in [low, high], or ConfigurationError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigurationError(f"parameter {name}: expected a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out) or not low <= out <= high:
        raise ConfigurationError(f"parameter {name}: {out} outside [{low}, {high}]")
    return out


def declare_float(
    node: Node, name: str, default: float, low: float, high: float, description: str, read_only: bool = False
) -> float:
    """Declare a ranged double parameter and return its checked value."""
    node.declare_parameter(name, float(default), float_descriptor(description, low, high, read_only))
    return check_float(name, node.get_parameter(name).value, low, high)


def declare_int(
    node: Node, name: str, default: int, low: int, high: int, description: str, read_only: bool = True
) -> int:
    """Declare a ranged integer parameter and return its value (``-p n:=2`` arrives as one)."""
    node.declare_parameter(
        name,
        int(default),
        ParameterDescriptor(
            description=description,
            type=ParameterType.PARAMETER_INTEGER,
            read_only=read_only,
            integer_range=[IntegerRange(from_value=int(low), to_value=int(high), step=1)],
        ),
    )
    value = node.get_parameter(name).value
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigurationError(f"parameter {name}: expected an integer in [{low}, {high}], got {value!r}")
    return value


def declare_string(
    node: Node,
    name: str,
    default: str,
    description: str,
    choices: Sequence[str] | None = None,
    read_only: bool = True,
) -> str:
    """Declare a string parameter, optionally one of ``choices``."""
    extra = f"one of {', '.join(choices)}" if choices else ""
    node.declare_parameter(
        name,
        default,
        ParameterDescriptor(
            description=description,
            type=ParameterType.PARAMETER_STRING,
            read_only=read_only,
            additional_constraints=extra,
        ),
    )
    value = node.get_parameter(name).value
    if not isinstance(value, str) or (choices and value not in choices):
        raise ConfigurationError(f"parameter {name}: {value!r} is not {extra or 'a string'}")
    return value


def declare_bool(node: Node, name: str, default: bool, description: str) -> bool:
    """Declare a read-only boolean parameter."""
    node.declare_parameter(
        name,
        default,
        ParameterDescriptor(description=description, type=ParameterType.PARAMETER_BOOL, read_only=True),
    )
    value = node.get_parameter(name).value
    if not isinstance(value, bool):
        raise ConfigurationError(f"parameter {name}: expected true or false, got {value!r}")
    return value


def declare_loop_parameters(node: Node) -> tuple[Scenario, str, str, float]:
    """The parameters every loop node shares (the ``/**`` section of config/ros/*.yaml).

    Returns (scenario, controller key, timing mode, sample period in s). The sample rate
    defaults to the scenario's step, so the scenario file stays the one source of truth.

    In lockstep every stamp is sim time, set by the simulator's /clock; the observer and the
    controller work on the stamps of their inputs and need no clock subscription of their own
    (``use_sim_time`` may still be set; it costs one /clock delivery per sample and node).
    """
    name = declare_string(node, "scenario", "slfm", "core scenario name (config/scenarios) or YAML path")
    key = declare_string(node, "controller", "proposed", "controller key in the scenario")
    timing = declare_string(node, "timing", LOCKSTEP, "lockstep (sim time) or realtime", TIMING_MODES)
    scenario = load_scenario(name)
    scenario.controller_spec(key)
    rate = declare_float(
        node, "rate_hz", 1.0 / scenario.step, 1.0, 20000.0, "sample rate [Hz]", read_only=True
    )
    return scenario, key, timing, 1.0 / rate
