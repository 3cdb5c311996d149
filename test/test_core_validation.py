"""Bad scenario input raises one clear ConfigurationError naming the file and the field.

Truth used here
---------------
* The contract of :mod:`egeso_smc_ros.core.errors`: every invalid model, design or scenario
  input is refused up front with a message naming the culprit, instead of a NaN or an obscure
  numpy error many steps later. Each case edits one field of the shipped example1.yaml, so the
  rest of the file is known to be valid (see test_core_scenarios).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from egeso_smc_ros.core.errors import ConfigurationError, DesignError
from egeso_smc_ros.core.scenario import Scenario, load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "config" / "scenarios"
BASE: dict[str, Any] = yaml.safe_load((SCENARIOS / "example1.yaml").read_text())
SOURCE = "bad.yaml"
MATRIX_PLANT = {"A": [[0.0, 1.0], [-2.0, -1.0]], "Bu": [0.0, 1.0], "Bf": [1.0, 0.0], "C": [1.0, 0.0]}


def _edited(edit: Callable[[dict[str, Any]], object]) -> dict[str, Any]:
    data = copy.deepcopy(BASE)
    edit(data)
    return data


def _load_and_build(data: dict[str, Any], key: str) -> Scenario:
    sc = parse_scenario(data, SOURCE)
    sc.build_loop(key)
    return sc


def _set(path: tuple[str, ...], value: object) -> Callable[[dict[str, Any]], None]:
    def edit(d: dict[str, Any]) -> None:
        for p in path[:-1]:
            d = d[p]
        d[path[-1]] = value

    return edit


def _pop(path: tuple[str, ...]) -> Callable[[dict[str, Any]], None]:
    def edit(d: dict[str, Any]) -> None:
        for p in path[:-1]:
            d = d[p]
        d.pop(path[-1])

    return edit


CASES = [
    # top level
    ("unknown top-level field", _set(("colour",), "red"), "proposed", r"unknown field\(s\) \['colour'\]"),
    ("missing horizon", _pop(("horizon",)), "proposed", r"horizon: missing"),
    ("negative horizon", _set(("horizon",), -1.0), "proposed", "horizon"),
    ("step longer than horizon", _set(("step",), 20.0), "proposed", "step"),
    ("boolean horizon", _set(("horizon",), True), "proposed", r"horizon: expected a number"),
    ("unknown mode", _set(("mode",), "discrete"), "proposed", r"mode: unknown 'discrete'"),
    (
        "initial state length",
        _set(("initial_state",), [1.0, 0.0, 0.0]),
        "proposed",
        r"initial_state: expected shape",
    ),
    (
        "initial state inf",
        _set(("initial_state",), [1.0, float("inf")]),
        "proposed",
        r"initial_state: contains non-finite",
    ),
    (
        "empty controllers",
        _set(("controllers",), {}),
        "proposed",
        r"controllers: expected a non-empty mapping",
    ),
    # plant
    ("plant not a mapping", _set(("plant",), [1, 2]), "proposed", r"plant: expected a mapping"),
    (
        "unknown preset",
        _set(("plant", "preset"), "example9"),
        "proposed",
        r"plant\.preset: unknown 'example9'",
    ),
    (
        "preset and matrices",
        _set(("plant", "A"), [[0.0]]),
        "proposed",
        r"plant: give either 'preset' or matrices",
    ),
    (
        "non-square A",
        _set(("plant",), {**MATRIX_PLANT, "A": [[0.0, 1.0, 0.0], [-2.0, -1.0, 0.0]]}),
        "proposed",
        r"plant\.A: must be square",
    ),
    (
        "Bu wrong length",
        _set(("plant",), {**MATRIX_PLANT, "Bu": [0.0, 1.0, 0.0]}),
        "proposed",
        r"plant\.Bu: expected shape",
    ),
    (
        "NaN in A",
        _set(("plant",), {**MATRIX_PLANT, "A": [[0.0, float("nan")], [-2.0, -1.0]]}),
        "proposed",
        r"plant\.A: contains non-finite",
    ),
    (
        "text in C",
        _set(("plant",), {**MATRIX_PLANT, "C": ["one", 0.0]}),
        "proposed",
        r"plant\.C: not a numeric matrix",
    ),
    (
        "missing Bf",
        _set(("plant",), {k: v for k, v in MATRIX_PLANT.items() if k != "Bf"}),
        "proposed",
        r"plant: missing \['Bf'\]",
    ),
    (
        "unknown internal term",
        _set(("plant",), {**MATRIX_PLANT, "internal_disturbance": {"function": "cosh"}}),
        "proposed",
        r"internal_disturbance\.function",
    ),
    (
        "saturation reversed",
        _set(("plant", "saturation"), {"lower": 3.0, "upper": 1.0}),
        "proposed",
        "saturation",
    ),
    (
        "saturation text",
        _set(("plant", "saturation"), {"lower": "low"}),
        "proposed",
        r"plant\.saturation\.lower",
    ),
    (
        "saturation unknown field",
        _set(("plant", "saturation"), {"min": -1.0}),
        "proposed",
        r"plant\.saturation: unknown field",
    ),
    # profiles
    (
        "unknown disturbance type",
        _set(("disturbance",), {"type": "ramp"}),
        "proposed",
        r"disturbance\.type: unknown 'ramp'",
    ),
    (
        "disturbance bad field",
        _set(("disturbance",), {"type": "step", "time": 6.0, "final": 3.0, "size": 1}),
        "proposed",
        r"disturbance: unknown field",
    ),
    (
        "setpoint missing field",
        _set(("setpoint",), {"type": "step", "time": 1.0}),
        "proposed",
        r"setpoint\.final: missing",
    ),
    ("setpoint as text", _set(("setpoint",), "zero"), "proposed", r"setpoint: expected a mapping"),
    # controllers
    (
        "unknown controller type",
        _set(("controllers", "proposed", "type"), "pid"),
        "proposed",
        r"controllers\.proposed\.type: unknown controller type 'pid'",
    ),
    (
        "controller not a mapping",
        _set(("controllers", "proposed"), [1, 2]),
        "proposed",
        r"^bad\.yaml: controllers\.proposed: expected a mapping, got list$",
    ),
    (
        "controller is null",
        _set(("controllers", "proposed"), None),
        "proposed",
        r"^bad\.yaml: controllers\.proposed: expected a mapping, got NoneType$",
    ),
    (
        "unknown controller field",
        _set(("controllers", "proposed", "gain"), 3.0),
        "proposed",
        r"^bad\.yaml: controllers\.proposed: unknown field\(s\) \['gain'\]",
    ),
    (
        "missing alpha",
        _pop(("controllers", "proposed", "alpha")),
        "proposed",
        r"controllers\.proposed\.alpha: missing",
    ),
    (
        "missing surface",
        _pop(("controllers", "lesosmc", "surface")),
        "lesosmc",
        r"controllers\.lesosmc\.surface: missing",
    ),
    (
        "k_s text",
        _set(("controllers", "proposed", "k_s"), "fast"),
        "proposed",
        r"controllers\.proposed\.k_s: expected a number",
    ),
    (
        "k_s negative",
        _set(("controllers", "proposed", "k_s"), -5.0),
        "proposed",
        r"controllers\.proposed\.k_s: must be positive",
    ),
    (
        "alpha NaN",
        _set(("controllers", "proposed", "alpha"), float("nan")),
        "proposed",
        r"controllers\.proposed\.alpha: must be finite",
    ),
    (
        "c1 zero",
        _set(("controllers", "proposed", "surface"), {"c1": 0.0}),
        "proposed",
        r"surface\.c1: must be positive",
    ),
    (
        "c Bu = 0",
        _set(("controllers", "proposed", "surface"), {"c": [1.0, 0.0], "c_d": 1.0}),
        "proposed",
        r"surface\.c: c Bu = 0",
    ),
    (
        "surface both forms",
        _set(("controllers", "proposed", "surface"), {"c1": 2.0, "c": [1.0, 1.0]}),
        "proposed",
        r"surface: give either c1",
    ),
    (
        "switching unknown",
        _set(("controllers", "lesosmc", "switching"), "tanh"),
        "lesosmc",
        r"controllers\.lesosmc\.switching: unknown 'tanh'",
    ),
    (
        "reading unknown",
        _set(("controllers", "egesobc", "disturbance_derivative"), "numeric"),
        "egesobc",
        r"controllers\.egesobc\.disturbance_derivative",
    ),
    (
        "remainder unknown",
        _set(("controllers", "egesobc", "compensator"), {"remainder": "approx"}),
        "egesobc",
        r"compensator\.remainder: unknown 'approx'",
    ),
    (
        "state feedback two ways",
        _set(("controllers", "gesobc", "state_feedback"), {"gain": [-4.0, -4.0], "poles": [-2.0, -3.0]}),
        "gesobc",
        r"state_feedback: give exactly one",
    ),
    (
        "state feedback gain shape",
        _set(("controllers", "gesobc", "state_feedback"), {"gain": [-4.0, -4.0, 1.0]}),
        "gesobc",
        r"state_feedback\.gain: expected shape",
    ),
    (
        "state feedback poles not Hurwitz",
        _set(("controllers", "gesobc", "state_feedback"), {"poles": [-2.0, 3.0]}),
        "gesobc",
        r"^bad\.yaml: controllers\.gesobc\.state_feedback\.poles: not Hurwitz",
    ),
    (
        "state feedback poles count",
        _set(("controllers", "egesobc", "state_feedback"), {"poles": [-2.0]}),
        "egesobc",
        r"^bad\.yaml: controllers\.egesobc\.state_feedback\.poles: expected 2 poles",
    ),
    (
        "state feedback surface without k_s",
        _set(("controllers", "gesobc", "state_feedback"), {"surface": {"c1": 20.0}}),
        "gesobc",
        r"state_feedback\.k_s: missing",
    ),
    # observers
    (
        "observer poles positive",
        _set(("controllers", "proposed", "observer", "poles"), 5.0),
        "proposed",
        r"observer\.poles: not Hurwitz",
    ),
    (
        "observer poles count",
        _set(("controllers", "proposed", "observer", "poles"), [-1.0, -2.0]),
        "proposed",
        r"observer\.poles: expected 4 poles",
    ),
    (
        "observer poles text",
        _set(("controllers", "proposed", "observer", "poles"), "fast"),
        "proposed",
        r"observer\.poles",
    ),
    (
        "observer k_d negative",
        _set(("controllers", "proposed", "observer", "k_d"), -1),
        "proposed",
        r"observer\.k_d",
    ),
    (
        "observer k_d text",
        _set(("controllers", "proposed", "observer", "k_d"), "two"),
        "proposed",
        r"observer\.k_d",
    ),
    (
        "observer initial state",
        _set(("controllers", "proposed", "observer", "initial_state"), "random"),
        "proposed",
        r"observer\.initial_state: unknown 'random'",
    ),
    (
        "observer unknown field",
        _set(("controllers", "proposed", "observer", "bandwidth"), 5.0),
        "proposed",
        r"observer: unknown field\(s\) \['bandwidth'\]",
    ),
    (
        "observer hold unknown",
        _set(("controllers", "proposed", "observer", "measurement_hold"), "cubic"),
        "proposed",
        r"observer\.measurement_hold",
    ),
]


@pytest.mark.parametrize(("edit", "key", "match"), [pytest.param(e, k, m, id=i) for i, e, k, m in CASES])
def test_bad_field_raises_one_clear_error(
    edit: Callable[[dict[str, Any]], object], key: str, match: str
) -> None:
    """One ConfigurationError (a ValueError) whose message names the source file and the field."""
    with pytest.raises(ConfigurationError, match=match) as info:
        _load_and_build(_edited(edit), key)
    message = str(info.value)
    assert message.startswith(SOURCE)
    assert f"controllers.{key}.{key}" not in message  # the controller named once
    assert "controller.poles" not in message


def test_design_error_names_the_file_and_the_controller() -> None:
    """A non-Hurwitz state_feedback.gain is a DesignError; it carries the same prefix."""
    edit = _set(("controllers", "gesobc", "state_feedback"), {"gain": [4.0, 4.0]})
    with pytest.raises(
        DesignError, match=r"^bad\.yaml: controllers\.gesobc\.state_feedback: A \+ Bu Kx is not Hurwitz"
    ):
        _load_and_build(_edited(edit), "gesobc")


def test_uncontrollable_pair_names_the_state_feedback_poles() -> None:
    """poles on an uncontrollable plant: the DesignError names state_feedback.poles."""
    plant = {**MATRIX_PLANT, "A": [[-1.0, 1.0], [0.0, -2.0]], "Bu": [1.0, 0.0]}
    data = _edited(_set(("plant",), plant))
    data["controllers"]["gesobc"]["state_feedback"] = {"poles": [-3.0, -4.0]}
    with pytest.raises(
        DesignError,
        match=r"^bad\.yaml: controllers\.gesobc\.state_feedback\.poles: the pair is not controllable",
    ):
        _load_and_build(data, "gesobc")


def test_unknown_controller_key() -> None:
    """Asking a scenario for a controller it does not define lists the known ones."""
    sc = parse_scenario(copy.deepcopy(BASE), SOURCE)
    with pytest.raises(
        ConfigurationError, match=r"unknown controller 'pid' \(known: gesobc, egesobc, lesosmc, proposed\)"
    ):
        sc.build_loop("pid")
    with pytest.raises(ConfigurationError, match="unknown controller"):
        sc.label("pid")


def test_unknown_scenario_name() -> None:
    """An unknown name lists the shipped scenarios; a missing .yaml path names the file."""
    with pytest.raises(ConfigurationError, match=r"scenario: unknown 'example9' \(known: .*example1"):
        load_scenario("example9")
    with pytest.raises(ConfigurationError, match=r"not found"):
        load_scenario("/nonexistent/dir/example1.yaml")


def test_malformed_yaml_file(tmp_path: Path) -> None:
    """A YAML syntax error is reported with the file and the line, not as a yaml traceback."""
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\nplant: {preset: example1\nhorizon: 1.0\n")
    with pytest.raises(ConfigurationError, match=r"broken\.yaml: malformed YAML at line \d+"):
        load_scenario(path)


def test_yaml_that_is_not_a_mapping(tmp_path: Path) -> None:
    """A file holding a list is refused up front."""
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigurationError, match=r"list\.yaml: expected a mapping"):
        load_scenario(path)


def test_scenario_from_a_written_file_and_search_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A valid file written to tmp_path loads by path and, via EGESO_SCENARIO_PATH, by name."""
    data = copy.deepcopy(BASE)
    data["name"] = "mine"
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(data))
    assert load_scenario(tmp_path / "mine.yaml").name == "mine"
    monkeypatch.setenv("EGESO_SCENARIO_PATH", str(tmp_path))
    assert load_scenario("mine").name == "mine"


@pytest.mark.parametrize("value", ["false", "true", 0, 1, None])
def test_reaching_phase_elimination_must_be_a_boolean(value: object) -> None:
    """A quoted "false" (or a number) must not silently mean true: only a YAML boolean."""
    data = _edited(_set(("controllers", "proposed", "reaching_phase_elimination"), value))
    with pytest.raises(
        ConfigurationError, match=r"^bad\.yaml: controllers\.proposed\.reaching_phase_elimination: "
    ):
        _load_and_build(data, "proposed")


@pytest.mark.parametrize("value", [True, False])
def test_reaching_phase_elimination_boolean_is_used(value: bool) -> None:
    """true and false reach the controller as given."""
    data = _edited(_set(("controllers", "proposed", "reaching_phase_elimination"), value))
    loop = parse_scenario(data, SOURCE).build_loop("proposed")
    assert loop.controller.reaching_phase_elimination is value


@pytest.mark.parametrize("state", ["x1", 1.7, 1.0, True, None, [0]])
def test_internal_disturbance_state_must_be_an_index(state: object) -> None:
    """A non-integer state index (text, a float, a boolean) is refused, naming the field."""
    plant = {**MATRIX_PLANT, "internal_disturbance": {"function": "exp", "state": state}}
    with pytest.raises(
        ConfigurationError, match=r"^bad\.yaml: plant\.internal_disturbance\.state: expected an integer"
    ):
        _load_and_build(_edited(_set(("plant",), plant)), "proposed")


def test_internal_disturbance_state_integer_is_used() -> None:
    """An integer index selects the state of the internal term."""
    plant = {**MATRIX_PLANT, "internal_disturbance": {"function": "exp", "state": 1}}
    sc = _load_and_build(_edited(_set(("plant",), plant)), "proposed")
    assert sc.plant.internal.state == 1


@pytest.mark.parametrize("names", [5, "ab", ["x", 2], {"x": 1}])
def test_state_names_must_be_a_list(names: object) -> None:
    """state_names that is not a list of strings is refused, naming plant.state_names."""
    plant = {**MATRIX_PLANT, "state_names": names}
    with pytest.raises(
        ConfigurationError, match=r"^bad\.yaml: plant\.state_names: expected a list of strings"
    ):
        _load_and_build(_edited(_set(("plant",), plant)), "proposed")


def test_state_names_list_is_used() -> None:
    """A list of strings names the states."""
    plant = {**MATRIX_PLANT, "state_names": ["position", "velocity"]}
    sc = _load_and_build(_edited(_set(("plant",), plant)), "proposed")
    assert sc.plant.state_names == ("position", "velocity")
