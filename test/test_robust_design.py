"""The robust redesign of the proposed controller (core/robust_design.py, runs/robust_design.py)
and the shipped ``proposed_robust`` of the SLFM scenarios.

Truth used here
---------------
* The sliding surface: the zeros of c (sI - A)^-1 Bu are the sliding poles, computed here as
  the roots of the numerator polynomial c adj(sI - A) Bu (from scipy.signal.ss2tf, a second
  method); with the paper's poles the surface is eq. 43's c (printed to 4 digits).
* The separation principle on the nominal plant: the linear loop of a design built by
  robust_spec has the sliding poles, -k_s and the observer poles placed.
* Observer poles: -bandwidth x spread^(i / (ng - 1)), a geometric progression.
* ``proposed_robust``: the issue's targets, each against an independent computation (its own
  simulation of the 1000 members, the dense margins search, the paper design's nominal run).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import yaml

from egeso_smc_ros.core.batch import plant_batch, simulate_batch
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.linear_loop import census, linear_loop
from egeso_smc_ros.core.margins import design_margins, margin_warnings
from egeso_smc_ros.core.robust_design import (
    CensusScore,
    RobustParameters,
    observer_poles,
    pole_set,
    robust_spec,
    sliding_surface,
)
from egeso_smc_ros.core.scenario import find_scenario, load_scenario, parse_scenario
from egeso_smc_ros.runs.robust_design import base_values, design_loop, parameters, search

PAPER_POLES = pole_set([-7.7843], [(15.2803, 0.54655)])  # -8.3515 +- 12.7961j


def _sorted(p: np.ndarray) -> np.ndarray:
    return p[np.lexsort((np.round(p.imag, 6), np.round(p.real, 6)))]


@pytest.mark.parametrize(
    "poles", [PAPER_POLES, pole_set([-2.0, -5.0, -40.0], []), pole_set([-9.0], [(30, 0.9)])]
)
def test_sliding_surface_has_the_poles_as_its_zeros(poles: tuple[complex, ...]) -> None:
    plant = load_scenario("slfm").plant
    c = sliding_surface(plant, poles)
    num, _ = scipy.signal.ss2tf(plant.A, plant.Bu, c[None, :], np.zeros((1, 1)))
    zeros = np.roots(np.trim_zeros(np.real_if_close(num[0]), "f"))
    np.testing.assert_allclose(_sorted(zeros), _sorted(np.array(poles)), rtol=1e-6)
    assert c @ plant.Bf[:, 0] == pytest.approx(1.0)


def test_the_paper_poles_give_eq_43() -> None:
    c = sliding_surface(load_scenario("slfm").plant, PAPER_POLES)
    np.testing.assert_allclose(c, [5.0, -24.3847, 1.0, -0.2], rtol=2e-4, atol=1e-4)


def test_observer_poles_and_bad_input() -> None:
    np.testing.assert_allclose(observer_poles(3, 10.0, 4.0), [-10.0, -20.0, -40.0])
    assert observer_poles(1, 7.0, 3.0) == [-7.0]
    with pytest.raises(ConfigurationError, match="bandwidth"):
        observer_poles(6, -1.0, 2.0)
    with pytest.raises(ConfigurationError, match="sliding poles"):
        sliding_surface(load_scenario("slfm").plant, [-1.0, -2.0])  # n - 1 = 3 needed
    with pytest.raises(ConfigurationError, match="proposed"):
        robust_spec(load_scenario("slfm").plant, {"type": "gesobc"}, _params())


def _params(c_d: float = 0.0) -> RobustParameters:
    return RobustParameters(pole_set([-6.0], [(12.0, 0.6)]), 9.0, 3.0, c_d, 15.0, 4.0)


def test_a_spec_places_sliding_reaching_and_observer_poles() -> None:
    sc = load_scenario("slfm")
    spec = robust_spec(sc.plant, sc.controller_spec("proposed"), _params())
    loop = design_loop(sc, "proposed", spec)
    want = np.concatenate([np.array(_params().sliding_poles), [-9.0], observer_poles(6, 15.0, 4.0)])
    got = linear_loop(loop).poles(sc.plant)
    np.testing.assert_allclose(_sorted(got), _sorted(want), rtol=1e-4)
    assert spec["disturbance_derivative"] == "estimate_rate" and spec["alpha"] == 3.0


def test_search_coordinates_of_the_paper_design_rebuild_it() -> None:
    sc = load_scenario("slfm")
    base = sc.controller_spec("proposed")
    values = base_values(sc.plant, base)
    assert values is not None
    spec = robust_spec(sc.plant, base, parameters(values, sc.plant.n))
    np.testing.assert_allclose(spec["surface"]["c"], base["surface"]["c"], rtol=1e-3, atol=1e-3)
    assert (values["k_s"], values["alpha"], values["c_d"]) == (30.0, 4.5, 1.0)
    assert (values["bandwidth"], values["spread"]) == (20.0, 3.0)


def test_census_value_orders_fraction_first_then_decay() -> None:
    assert CensusScore(1.0, 10.0).value() > CensusScore(0.9999, -5.0).value()
    assert CensusScore(1.0, -3.0).value() > CensusScore(1.0, -1.0).value()
    assert CensusScore(1.0, -5.0).value() == CensusScore(1.0, -50.0).value()  # capped


def test_a_short_search_returns_a_design_within_the_limits() -> None:
    """Four trials over 20 members (the first is the base design): the winner meets the nominal
    limits, and its reported census and member figures are those of its own spec rebuilt here."""
    data = yaml.safe_load(find_scenario("slfm_robustness").read_text())
    data["uncertainty"]["samples"] = 20
    data["horizon"] = 6.0
    data["transient_end"] = 5.0
    data["disturbance"] = {"type": "pulse", "start": 5.0, "stop": 5.5, "amplitude": 0.157}
    sc = parse_scenario(data, "small")
    result = search(sc, trials=4, finalists=1)
    best = result["best"]
    assert best["nominal"]["IAE_p50"] <= result["iae_limit"]
    assert best["nominal"]["alpha_max"] <= 0.02 and best["nominal"]["u_max"] <= 10.0
    u = sc.uncertainty
    assert u is not None
    arr = u.arrays(u.draws())
    loop = design_loop(sc, "proposed", best["spec"])
    _, stable = census(linear_loop(loop), arr.A, arr.Bu, arr.C)
    assert best["census"][0] == stable.mean()
    res = simulate_batch(
        plant_batch(loop, [u.plant(d) for d in u.draws()]), sc.horizon, sc.step,
        transient_end=sc.transient_end,
    )  # fmt: skip
    assert best["members"]["settled"] == res.settled.mean()


# --- the shipped design ---------------------------------------------------------------------------


def test_proposed_robust_is_linearly_stable_on_every_member_with_30_pct_margins() -> None:
    sc = load_scenario("slfm_robustness")
    u = sc.uncertainty
    assert u is not None
    arr = u.arrays(u.draws())
    lin = linear_loop(sc.build_loop("proposed_robust"))
    _, stable = census(lin, arr.A, arr.Bu, arr.C)
    assert stable.all() and len(stable) == 1000
    _, paper = census(linear_loop(sc.build_loop("proposed")), arr.A, arr.Bu, arr.C)
    assert paper.mean() < 0.3  # the 25.7 %
    dm = design_margins(sc, "proposed_robust")
    for m in dm.margins:
        for margin in (m.up, m.down):
            assert margin is None or margin >= 30.0, (m.label, margin)
    assert margin_warnings(sc, ["proposed_robust"]) == []
    assert margin_warnings(sc, ["proposed"]) != []


def test_proposed_robust_nominal_run_is_within_the_limits() -> None:
    sc = load_scenario("slfm")
    runs = [
        simulate_batch([sc.build_loop(key)], sc.horizon, sc.step, transient_end=sc.transient_end)
        for key in ("proposed", "proposed_robust")
    ]
    paper, robust = (r.member(0) for r in runs)
    assert abs(robust["IAE"] / paper["IAE"] - 1) <= 0.2
    assert robust["peak_abs_alpha"] <= 0.02 and robust["peak_abs_u"] <= 10.0
    assert all(r.settled[0] for r in runs)


@pytest.mark.slow
def test_proposed_robust_is_stable_and_settled_on_the_1000_members() -> None:
    sc = load_scenario("slfm_robustness")
    u = sc.uncertainty
    assert u is not None
    loop = sc.build_loop("proposed_robust")
    res = simulate_batch(
        plant_batch(loop, [u.plant(d) for d in u.draws()]), sc.horizon, sc.step,
        transient_end=sc.transient_end,
    )  # fmt: skip
    assert not res.diverged.any() and res.settled.all()
    assert np.max(res.indices["peak_abs_u"]) <= 10.0
