"""An arm of one's own: the template scenario (config/scenarios/template_own_arm.yaml), run by
path, and the one-line reasons a design gives where a plant breaks its assumptions.

Truths: physics of the loop (an extended-state-observer controller holds y at r against a
constant disturbance: the step is reached and the disturbance rejected), the saturation range,
the core's own sampled loop (the ROS run by path equals it), and the text of the errors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from egeso_smc_ros.core import load_scenario, simulate
from egeso_smc_ros.core.errors import DesignError

TEMPLATE = Path(__file__).resolve().parents[1] / "config" / "scenarios" / "template_own_arm.yaml"


@pytest.mark.parametrize("controller", ["gesobc", "proposed"])
def test_the_template_reaches_the_step_and_rejects_the_disturbance(controller: str) -> None:
    sc = load_scenario(str(TEMPLATE))
    res = simulate(sc.build_loop(controller), sc.horizon, sc.step, mode="sampled")
    r = sc.build_loop(controller).setpoint(sc.horizon)
    before = res.t < sc.transient_end
    assert abs(res.x[before, 0][-1] - r) < 0.02 * r  # settled before the disturbance at 3 s
    assert abs(res.x[-1, 0] - r) < 0.02 * r  # and back after it: d is estimated and cancelled
    assert np.all(res.u <= sc.saturation.upper) and np.all(res.u >= sc.saturation.lower)


def edited(tmp_path: Path, change: dict) -> str:
    spec = yaml.safe_load(TEMPLATE.read_text())
    for path, value in change.items():
        node = spec
        keys = path.split(".")
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
    out = tmp_path / "my_arm.yaml"
    out.write_text(yaml.safe_dump(spec))
    return str(out)


@pytest.mark.parametrize(
    "change, reason, option",
    [
        ({"plant.Bu": [[0.0], [0.0]]}, "the pair is not controllable", "give the gain itself"),
        ({"plant.C": [[0.0, 1.0]]}, "the pair is not observable", "give the gain itself"),
        (
            {"controllers.gesobc.state_feedback": {"gain": [1.0, 1.0]}},
            "A + Bu Kx is not Hurwitz",
            "state_feedback.poles in the open left half-plane",
        ),
    ],
    ids=["uncontrollable", "unobservable", "unstable gain"],
)
def test_a_broken_assumption_gets_its_reason_and_the_option_that_works(
    tmp_path: Path, change: dict, reason: str, option: str
) -> None:
    sc = load_scenario(edited(tmp_path, change))
    with pytest.raises(DesignError) as err:
        sc.build_loop("gesobc")
    message = str(err.value)
    assert "\n" not in message and reason in message and option in message, message
    assert "my_arm.yaml: controllers.gesobc." in message, message  # the file and the field


@pytest.mark.slow
@pytest.mark.ros
def test_bringup_runs_a_scenario_file_by_path_and_equals_the_core(ros_domain: int, tmp_path: Path) -> None:
    from egeso_smc_ros.runs import closed_loop

    duration = 1.0
    sc = load_scenario(str(TEMPLATE))
    ref = simulate(sc.build_loop("gesobc"), duration, sc.step, mode="sampled")
    bag = tmp_path / "bag"
    run = closed_loop.run_closed_loop(str(TEMPLATE), "gesobc", "lockstep", duration, bag=bag)
    np.testing.assert_array_equal(run.t, ref.t)
    np.testing.assert_allclose(run.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.u, ref.u, rtol=0, atol=1e-9)


def test_reproduce_takes_a_scenario_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``reproduce my_arm.yaml``: the indices of its controllers (no paper column), equal to the
    core's run of the same file."""
    from egeso_smc_ros import reproduce

    out = tmp_path / "run.json"
    assert reproduce.main([str(TEMPLATE), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "template_own_arm" in printed and "GESOBC" in printed and "EGESO-SMC" in printed
    payload = __import__("json").loads(out.read_text())
    sc = load_scenario(str(TEMPLATE))
    for key in ("gesobc", "proposed"):
        ref = simulate(sc.build_loop(key), sc.horizon, sc.step, sc.mode).indices()
        assert payload["controllers"][sc.label(key)]["IAE"] == pytest.approx(ref["IAE"], rel=1e-12)
