"""Stability margins at design time (core/margins.py) and the margins command.

Truth used here
---------------
* Closed form, a first-order plant x' = a x + b u + d, y = x (nominal a0 = b0 = 1), with GESOBC
  (eq. 2-4): state-feedback pole lambda = -1 (k = -2), GESO poles a double -p (l1 = 2p + 1,
  l2 = p^2), so Kf = -1 (eq. 3). The loop [x, x-hat, d-hat] has the characteristic polynomial
      s^3 + (l1 - a - lambda) s^2 + (l2 - a (l1 - lambda) - rho (lambda - a0) l1 + (rho - 1) l2) s
      - rho l2 lambda
  for a true plant a, b = rho b0. Routh-Hurwitz (all coefficients positive, a2 a1 > a0):
  - b varies (a = a0): stable iff rho > (2p + 1)(2p + 2) / ((2p + 1)(p^2 + 4p + 2) - p^2);
  - a varies (p = 2, rho = 1): (6 - a)(14 - 6a) > 4, stable iff a < (25 - sqrt(145)) / 6.
* A second method: a dense linear scan of the eigenvalues at 0.01 % steps finds the same
  first loss of stability as the grid and bisection.
* A third: without saturation the SLFM loop 1 % inside the Km margin decays and 1 % beyond it
  grows (simulation, not eigenvalues).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from egeso_smc_ros import margins as margins_cli
from egeso_smc_ros.core.batch import plant_batch, simulate_batch
from egeso_smc_ros.core.linear_loop import linear_loop
from egeso_smc_ros.core.margins import (
    TOLERANCE,
    design_margins,
    margin_warning,
    margin_warnings,
    scenario_margins,
    stability_margins,
)
from egeso_smc_ros.core.plant import Saturation
from egeso_smc_ros.core.scenario import find_scenario, load_scenario, parse_scenario
from egeso_smc_ros.core.uncertainty import default_spec


def _scalar_scenario(p: float, uncertainty: dict | None = None) -> object:
    data = {
        "plant": {"A": [[1.0]], "Bu": [[1.0]], "Bf": [[1.0]], "C": [[1.0]]},
        "horizon": 1.0,
        "controllers": {
            "g": {
                "type": "gesobc",
                "state_feedback": {"poles": [-1.0]},
                "observer": {"k_d": 0, "poles": [-p, -p]},
            }
        },
    }
    if uncertainty is not None:
        data["uncertainty"] = uncertainty
    return parse_scenario(data, "scalar")


def _by_label(dm: object) -> dict:
    return {m.label: m for m in dm.margins}  # type: ignore[attr-defined]


@pytest.mark.parametrize("p", [2.0, 3.0, 5.0])
def test_input_gain_margin_of_a_first_order_plant_is_the_routh_boundary(p: float) -> None:
    rho = (2 * p + 1) * (2 * p + 2) / ((2 * p + 1) * (p * p + 4 * p + 2) - p * p)
    (dm,) = scenario_margins(_scalar_scenario(p))  # no block: the default set, A[0,0] and Bu[0]
    b = _by_label(dm)["Bu[0,0]"]
    assert b.up is None  # rho only enters a0 > 0 and the Routh product from below
    assert b.down == pytest.approx(100 * (1 - rho), abs=100 * TOLERANCE)


def test_plant_pole_margin_of_a_first_order_plant_is_the_routh_boundary() -> None:
    a_star = (25 - math.sqrt(145)) / 6  # root of 6 a^2 - 50 a + 80 below the a1 > 0 bound 7/3
    block = {"samples": 1, "matrices": {"A[0,0]": {"uniform_pct": 10}}}
    (dm,) = scenario_margins(_scalar_scenario(2.0, block))
    (a,) = dm.margins
    assert a.name == "A[0,0]"
    assert a.up == pytest.approx(100 * (a_star - 1), abs=100 * TOLERANCE)
    assert a.down is None


def test_slfm_margins_agree_with_a_dense_scan() -> None:
    sc = load_scenario("slfm_robustness")
    u = sc.uncertainty
    assert u is not None
    (dm,) = scenario_margins(sc, ["proposed"])
    lin = linear_loop(sc.build_loop("proposed"))
    checked = 0
    for m in dm.margins:
        for sign, margin in ((+1, m.up), (-1, m.down)):
            if margin is None or margin > 60:
                continue
            steps = np.arange(1, int(margin * 100) + 101) / 1e4  # 0.01 % steps to 1 % beyond
            plants = [u.plant_at({m.name: m.nominal * (1 + sign * d)}) for d in steps]
            A = np.stack([p.A for p in plants])
            Bu = np.stack([p.Bu[:, 0] for p in plants])
            C = np.stack([p.C[0] for p in plants])
            stable = np.max(np.linalg.eigvals(lin.matrices(A, Bu, C)).real, axis=1) < 0
            first = 100 * steps[np.argmin(stable)]
            assert not stable.all() and stable[: np.argmin(stable)].all()
            assert first - 0.01 - 1e-9 <= margin <= first + 1e-9, (m.label, sign, margin, first)
            checked += 1
    assert checked == 6  # the issue's table: Ks and Km both ways, Rm up, Kt down


def test_the_km_margin_separates_decay_from_growth_in_simulation() -> None:
    sc = load_scenario("slfm_robustness")
    u = sc.uncertainty
    assert u is not None
    (dm,) = scenario_margins(sc, ["proposed"])
    km = _by_label(dm)["Km"]
    assert km.up == pytest.approx(7.045, abs=0.01)  # the issue: +7.0 %
    loop = sc.build_loop("proposed")
    loop.controller.saturation = Saturation()
    plants = [u.plant_at({"constants.Km": km.nominal * (1 + (km.up + s) / 100)}) for s in (-1.0, 1.0)]
    runs = simulate_batch(plant_batch(loop, plants), 11.0, 1e-3, keep_trajectories=True).trajectories
    assert runs is not None
    for run, grows in zip(runs, (False, True), strict=True):
        early = np.abs(run.e[(run.t > 4) & (run.t < 6)]).max()
        late = np.abs(run.e[(run.t > 9) & (run.t < 11)]).max()
        assert (late > 3 * early) if grows else (late < early / 3)


def test_the_issue_table_of_the_four_slfm_designs() -> None:
    want = {  # issue 19, one constant at a time (never = None), rounded there to 0.1 % or 1 %
        "gesobc": {"Ks": (None, 92.6), "Kt": (None, 85.0), "Km": (None, None)},
        "lesosmc": {"Ks": (24.0, 38.6), "Rm": (13.6, None), "Kt": (None, 12.0), "Km": (12.2, 31.0)},
        "proposed": {"Ks": (6.3, 13.6), "Rm": (6.4, None), "Kt": (None, 6.0), "Km": (7.0, 44.1)},
    }
    for dm in scenario_margins(load_scenario("slfm_robustness"), list(want)):
        got = _by_label(dm)
        for name, (up, down) in want[dm.key].items():
            for value, expected in ((got[name].up, up), (got[name].down, down)):
                assert (value is None) if expected is None else value == pytest.approx(expected, abs=0.05)


def test_ranges_searched_and_the_default_quantities() -> None:
    sc = load_scenario("slfm")  # no uncertainty block
    assert sc.uncertainty is None
    dm = design_margins(sc, "gesobc")
    assert "default" in dm.quantities
    names = [m.label for m in dm.margins]
    assert names == ["Rm", "Kt", "Km", "eta_g", "eta_m", "Beq", "Jeq", "Ks", "Jl"]  # Kg is exact
    by = _by_label(dm)
    assert by["Km"].up is None and by["Km"].down is None
    assert by["Km"].up_limit == pytest.approx(900.0) and by["Km"].down_limit == pytest.approx(99.0)
    assert by["eta_g"].up_limit == pytest.approx(100 * (1 / 0.9 - 1))  # an efficiency stops at 1
    ex1 = load_scenario("example1")
    assert list(default_spec(ex1.plant)["matrices"]) == [
        "A[1,0]",
        "A[1,1]",
        "Bu[1]",
    ]  # A[0,1] = 1 is kinematics


def test_sampled_loop_margins_are_close_to_the_continuous_ones_at_1_khz() -> None:
    """The near margins (under 20 %) barely move at 1 kHz; far away the sampled loop can lose
    stability where the continuous one does not (a large input gain against the sample rate)."""
    sc = load_scenario("slfm_robustness")
    cont = _by_label(design_margins(sc, "proposed"))
    samp = design_margins(sc, "proposed", loop="sampled")
    assert samp.loop == "sampled" and samp.nominal_stable
    near = 0
    for name, m in _by_label(samp).items():
        for a, b in ((m.up, cont[name].up), (m.down, cont[name].down)):
            if b is not None and b < 20:
                assert a == pytest.approx(b, rel=0.05)
                near += 1
    assert near == 5


def test_an_unstable_nominal_loop_has_zero_margins_and_a_warning() -> None:
    data = yaml.safe_load(find_scenario("slfm").read_text())
    data["controllers"]["egesobc"]["compensator"] = {"remainder": "exact"}  # undamped ±20.89j
    sc = parse_scenario(data, "slfm_exact")
    with pytest.warns(UserWarning, match="rings forever"):
        dm = design_margins(sc, "egesobc")
    assert not dm.nominal_stable
    assert all(m.up == 0.0 and m.down == 0.0 for m in dm.margins)
    assert "unstable on the nominal plant" in (margin_warning(dm) or "")


def test_the_warning_names_the_constant_and_the_margin() -> None:
    sc = load_scenario("slfm_robustness")
    proposed, gesobc = scenario_margins(sc, ["proposed", "gesobc"])
    text = margin_warning(proposed)
    assert text is not None and "Kt -6.0 %" in text and "below nominal" in text
    assert margin_warning(gesobc) is None  # smallest Kt -85 %
    assert margin_warning(proposed, threshold_pct=5.0) is None
    assert margin_warning(gesobc, threshold_pct=90.0) is not None


def test_margins_of_a_design_around_another_plant() -> None:
    """The API the identification command uses: a design's loop, an uncertainty around a plant."""
    sc = load_scenario("slfm_robustness")
    assert sc.uncertainty is not None
    lin = linear_loop(sc.build_loop("proposed"))
    (ks,) = stability_margins(lin, sc.uncertainty, names=["constants.Ks"])
    assert ks.up == pytest.approx(6.3, abs=0.05)


# --- the command ------------------------------------------------------------------------------------


def test_command_prints_the_table_and_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.json"
    code = margins_cli.main(["slfm_robustness", "--controllers", "gesobc,proposed", "--json", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "the scenario's uncertainty block" in captured.out
    row = next(line for line in captured.out.splitlines() if line.startswith("Proposed  "))
    assert "+7.0 % / -44.1 %" in row and "Kt -6.0 %" in row
    assert "warning: Proposed: smallest stability margin Kt -6.0 %" in captured.err
    payload = json.loads(out.read_text())
    assert [d["key"] for d in payload["designs"]] == ["gesobc", "proposed"]
    proposed = payload["designs"][1]
    assert proposed["smallest"] == {
        "name": "Kt",
        "direction": "down",
        "percent": pytest.approx(6.0, abs=0.05),
    }
    assert len(proposed["poles"]) == 10 and proposed["nominal_stable"]


def test_command_refuses_bad_input_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert margins_cli.main(["slfm", "--controllers", "pid"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown controller 'pid'" in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant: {preset: slfm}\nhorizon: [1\n")
    assert margins_cli.main([str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "malformed YAML" in err
    data = yaml.safe_load(find_scenario("slfm_robustness").read_text())
    data["uncertainty"]["constants"]["Kz"] = {"uniform_pct": 5}
    odd = tmp_path / "odd.yaml"
    odd.write_text(yaml.safe_dump(data))
    assert margins_cli.main([str(odd)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown constant 'Kz'" in err


# --- the warning where the user designs --------------------------------------------------------------


def test_margin_warnings_name_the_constant_and_agree_with_the_full_search() -> None:
    """The warning searches only up to the threshold (a coarser grid): its margin is the full
    search's (the same bisection), and a design whose margins are all wider gives no line."""
    sc = load_scenario("slfm_robustness")
    lines = margin_warnings(sc)
    assert lines == [
        "Proposed: smallest stability margin Kt -6.0 % (under 10 %): the linear loop loses "
        "stability when Kt is 6.0 % below nominal"
    ]
    full = _by_label(design_margins(sc, "proposed"))
    near = _by_label(design_margins(sc, "proposed", within=0.1))
    for name in ("Ks", "Rm", "Kt", "Km"):
        for a, b in ((near[name].up, full[name].up), (near[name].down, full[name].down)):
            assert (a is None and (b is None or b > 10.0)) or a == pytest.approx(b, abs=100 * TOLERANCE)
    assert margin_warnings(sc, ["lesosmc"], threshold_pct=13.0) == [
        "LESOSMC: smallest stability margin Kt -12.0 % (under 13 %): the linear loop loses "
        "stability when Kt is 12.0 % below nominal"
    ]
    assert margin_warnings(load_scenario("example1")) == []  # the default ±10 % set: nothing near


def test_reproduce_says_the_warning(capsys: pytest.CaptureFixture[str]) -> None:
    from egeso_smc_ros import reproduce

    assert reproduce.main(["slfm_robustness", "--controllers", "gesobc,proposed"]) == 0
    err = capsys.readouterr().err
    assert "reproduce: warning: Proposed: smallest stability margin Kt -6.0 %" in err
    assert "GESOBC: smallest" not in err
