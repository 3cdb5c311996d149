"""Parameters declared once, as data (nodes/parameters.py), against rclpy nodes in this process.

Truths: what rclpy itself reports for a declared parameter (``describe_parameter``: type, range,
read-only; ``set_parameters``: accepted or refused) and the value it holds; the refusal of a bad
value as one line naming the parameter (ConfigurationError, or rclpy's own ParameterException
for a value outside a descriptor's range).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from egeso_smc_ros.core.errors import ConfigurationError  # noqa: E402
from egeso_smc_ros.core.scenario import load_scenario  # noqa: E402
from egeso_smc_ros.nodes import node_parameters, parameter_tables  # noqa: E402
from egeso_smc_ros.nodes.parameters import (  # noqa: E402
    ParameterSpec,
    RuntimeDefault,
    declare_parameters,
    parameter,
    parameter_specs,
)


@dataclass(frozen=True)
class Example:
    """One parameter of each kind the nodes use."""

    gain: float = parameter(2.0, "a gain", low=0.0, high=10.0, unit="V", read_only=False)
    count: int = parameter(3, "a count", low=1, high=5)
    mode: str = parameter("a", "a mode", choices=("a", "b"))
    flag: bool = parameter(True, "a flag")
    cpus: tuple[int, ...] = parameter((), "some CPUs")
    rate: float = parameter(
        RuntimeDefault("twice the base", lambda c: 2.0 * c["base"]), "a rate", low=1, high=1e3
    )
    tuned: float = parameter(1.0, "a live gain", low=0.0, high=5.0, read_only=False, live=True)


@pytest.fixture(scope="module")
def context(ros_domain: int) -> Iterator[Any]:
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=[])
    yield ctx
    rclpy.shutdown(context=ctx)


def declared(context: Any, *overrides: Parameter) -> tuple[Any, Example]:
    node = rclpy.create_node(
        "parameters_test",
        context=context,
        start_parameter_services=False,
        parameter_overrides=list(overrides),
    )
    try:
        return node, declare_parameters(node, Example, {"base": 50.0})
    except Exception:
        node.destroy_node()
        raise


def test_the_declaration_gives_typed_values_and_rclpy_the_descriptors(context: Any) -> None:
    node, values = declared(context)
    try:
        assert values == Example(2.0, 3, "a", True, (), 100.0, 1.0)  # the run-time default: 2 x 50
        assert isinstance(values.gain, float) and isinstance(values.count, int)
        gain = node.describe_parameter("gain")
        assert gain.type == ParameterType.PARAMETER_DOUBLE and gain.dynamic_typing
        assert (gain.floating_point_range[0].from_value, gain.floating_point_range[0].to_value) == (0.0, 10.0)
        assert gain.description == "a gain [V]"
        count = node.describe_parameter("count")
        assert count.read_only and (count.integer_range[0].from_value, count.integer_range[0].to_value) == (
            1,
            5,
        )
        assert node.describe_parameter("mode").additional_constraints == "one of a, b"
        assert node.get_parameter("rate").value == 100.0
    finally:
        node.destroy_node()


def test_an_integer_for_a_double_is_taken_as_a_double(context: Any) -> None:
    node, values = declared(context, Parameter("gain", value=5))
    node.destroy_node()
    assert values.gain == 5.0 and isinstance(values.gain, float)


@pytest.mark.parametrize(
    ("override", "error", "line"),
    [
        (Parameter("gain", value=11), ConfigurationError, "parameter gain: 11.0 outside [0.0, 10.0]"),
        (Parameter("gain", value=True), ConfigurationError, "parameter gain: expected a number, got True"),
        (Parameter("mode", value="c"), ConfigurationError, "parameter mode: 'c' is not one of a, b"),
        (Parameter("gain", value=11.5), ParameterException, "gain"),  # rclpy's own range check
        (Parameter("count", value=9), ParameterException, "count"),
        (Parameter("flag", value="yes"), ParameterException, "flag"),  # wrong type: rclpy's
    ],
    ids=["int-out-of-range", "bool-for-double", "choice", "double-out-of-range", "int-range", "type"],
)
def test_a_bad_value_is_refused_in_one_line_naming_the_parameter(
    context: Any, override: Parameter, error: type[Exception], line: str
) -> None:
    with pytest.raises(error) as caught:
        declared(context, override)
    message = str(caught.value).splitlines()[0]
    assert line in message


def test_read_only_refuses_a_change_and_the_others_accept_one(context: Any) -> None:
    node, _ = declared(context)
    try:
        refused = node.set_parameters([Parameter("count", value=4)])[0]
        assert not refused.successful
        assert node.set_parameters([Parameter("tuned", value=2.0)])[0].successful
        assert node.set_parameters([Parameter("tuned", value=6.0)])[0].successful is False  # range
    finally:
        node.destroy_node()


def test_spec_checks_without_a_node() -> None:
    spec = ParameterSpec("c", ParameterType.PARAMETER_DOUBLE_ARRAY, (1.0,), "a row", -1.0, 1.0)
    assert spec.check([1, -0.5]) == (1.0, -0.5)
    with pytest.raises(ConfigurationError, match=r"parameter c: 2\.0 outside"):
        spec.check([0.0, 2.0])
    nan = ParameterSpec("x", ParameterType.PARAMETER_DOUBLE, 0.0, "x", 0.0, 1.0)
    with pytest.raises(ConfigurationError, match="parameter x"):
        nan.check(float("nan"))
    assert spec.descriptor().floating_point_range == []  # an array's range is checked, not described


def test_every_node_declaration_is_well_formed() -> None:
    """Each table's names are unique, each spec's default passes its own check, and the
    read-only, live and range flags are consistent."""
    scenario = load_scenario("slfm")
    context = {"scenario": scenario, "timing": "realtime", "spec": scenario.controller_spec("proposed")}
    for table, groups in parameter_tables.TABLES.items():
        specs = [spec for group, _ in groups for spec in group]
        names = [spec.name for spec in specs]
        assert len(names) == len(set(names)), table
        for spec in specs:
            assert spec.description and not (spec.live and spec.read_only), spec.name
            absent = isinstance(spec.default, RuntimeDefault) and spec.default.compute(context) is None
            if not absent:  # a gain this controller has not (declared only where it is)
                spec.check(spec.default_value(context))
            if spec.kind in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER):
                assert spec.low is not None and spec.high is not None and spec.low <= spec.high, spec.name
    assert {s.name for s in parameter_specs(node_parameters.SimulatorParameters)} >= {
        "duration",
        "noise_seed",
    }
