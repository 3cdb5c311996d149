"""The two equivalences of the notes: linear sliding-mode laws are state feedback in disguise.

Truth used here
---------------
With sigma = c (x-hat - x_ref) + c_d d-hat and sigma' = -k_s sigma imposed, the proposed law
without reaching-phase elimination is u = Kx x-hat - (c Bu)^-1 [(c Bf + k_s c_d) d-hat
+ c_d d-hat'] + (set-point term), Kx = -(c Bu)^-1 (c A + k_s c). For an output surface
(sigma = c1 (y - r) + y') this cancels d in y exactly, so N_f/N_u is the polynomial
(c Bu)^-1 [(c Bf + k_s c_d) + c_d s] and EGESOBC synthesised from the same Kx produces the
same u; at s = 0 the same identity gives Kf = -(c Bf + k_s c_d)/(c Bu), so LESOSMC with eta = 0
is GESOBC. Both must agree to round-off on the same integrator (same observer, same reading of
d-hat', same plant with its nonlinear internal disturbance).

Also checked: the closed-loop poles of the equivalent Kx are {-k_s} plus the zeros of
(A, Bu, c), i.e. the sliding dynamics, and for Example 1 Kx = [2 - k_s c1, 1 - c1 - k_s].
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.compensator import synthesize_compensator
from egeso_smc_ros.core.controllers import EGESOBC, EGESOSMC, GESOBC, LESOSMC, equivalent_state_feedback
from egeso_smc_ros.core.observer import ExtendedStateObserver
from egeso_smc_ros.core.profiles import Constant, ExpTransient, Profile, Step
from egeso_smc_ros.core.scenario import parse_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, simulate
from egeso_smc_ros.core.surface import explicit_surface, output_surface
from egeso_smc_ros.core.zeros import invariant_zeros

SCENARIOS = Path(__file__).resolve().parents[1] / "config" / "scenarios"

#: name -> (c1, k_s, alpha, x0, disturbance)
CASES: dict[str, tuple[float, float, float, list[float], Profile]] = {
    "example1": (20.0, 5.0, 4.5, [1.0, 0.0], Step(1.0, 3.0)),
    "example2": (50.0, 20.0, 2.0, [0.0, 0.0, 0.1], ExpTransient(0.5, 5.0, 2.0)),
}
HORIZON, DT = 3.0, 2e-3
TOL = 1e-9


def _max_u_difference(a: object, b: object) -> float:
    assert a.diverged_at is None and b.diverged_at is None  # type: ignore[attr-defined]
    return float(np.max(np.abs(a.u - b.u)))  # type: ignore[attr-defined]


def test_example1_equivalent_gain_closed_form() -> None:
    """c = [c1, 1]: Kx = -(c A + k_s c) = [2 - k_s c1, 1 - c1 - k_s] = [-98, -24]."""
    p = plants.example1()
    Kx = equivalent_state_feedback(p, output_surface(p, 20.0), 5.0)
    np.testing.assert_allclose(Kx, [-98.0, -24.0], rtol=1e-12)


@pytest.mark.parametrize(
    ("name", "surface", "k_s"),
    [
        ("example1", {"c1": 20.0}, 5.0),
        ("example2", {"c1": 50.0}, 20.0),
        ("slfm", {"c": [5.0, -24.3847, 1.0, -0.2]}, 30.0),
    ],
)
def test_equivalent_gain_poles_are_ks_and_surface_zeros(
    name: str, surface: dict[str, object], k_s: float
) -> None:
    """eig(A + Bu Kx) = {-k_s} U zeros of (A, Bu, c): reaching mode plus sliding dynamics."""
    p = plants.preset(name)
    s = output_surface(p, surface["c1"]) if "c1" in surface else explicit_surface(p, surface["c"], 1.0)
    Kx = equivalent_state_feedback(p, s, k_s)
    want = np.sort_complex(np.concatenate([[-k_s], invariant_zeros(p.A, p.Bu, s.c)]))
    got = np.sort_complex(np.linalg.eigvals(p.A + p.Bu @ Kx[None, :]))
    np.testing.assert_allclose(np.poly(got), np.real(np.poly(want)), rtol=1e-8)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("reading", ["observer_state", "estimate_rate"])
def test_proposed_without_rpe_equals_egesobc(name: str, reading: str) -> None:
    """Proposed (no reaching-phase elimination) == EGESOBC with the equivalent Kx."""
    c1, k_s, alpha, x0, dist = CASES[name]
    p = plants.preset(name)
    surface = output_surface(p, c1)
    Kx = equivalent_state_feedback(p, surface, k_s)
    comp = synthesize_compensator(p, Kx)
    assert comp.order == 0  # the exact rejection law has no remainder
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * (p.n + 2))
    smc = EGESOSMC(p, surface, k_s, alpha, reaching_phase_elimination=False, disturbance_derivative=reading)
    bc = EGESOBC(p, Kx, comp, disturbance_derivative=reading)
    a = simulate(ClosedLoop(p, obs, smc, disturbance=dist, x0=x0), HORIZON, DT)
    b = simulate(ClosedLoop(p, obs, bc, disturbance=dist, x0=x0), HORIZON, DT)
    assert np.max(np.abs(a.u)) > 1.0  # a non-trivial run
    assert _max_u_difference(a, b) < TOL
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("r", [0.0, 0.5])
def test_lesosmc_with_zero_eta_equals_gesobc(name: str, r: float) -> None:
    """LESOSMC (eta = 0) == GESOBC with the equivalent Kx on the same linear ESO.

    With r != 0 both laws are affine in x-hat with the same slope and both return the
    equilibrium input at x_ref, so the identity extends to set-point tracking.
    """
    c1, k_s, _, x0, dist = CASES[name]
    p = plants.preset(name)
    surface = output_surface(p, c1)
    Kx = equivalent_state_feedback(p, surface, k_s)
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * (p.n + 1))
    les = LESOSMC(p, surface, k_s, eta=0.0)
    ges = GESOBC(p, Kx)
    assert ges.Kf == pytest.approx(-((surface.c @ p.Bf).item() + k_s * surface.c_d) / surface.c_bu, rel=1e-10)
    loop_args = {"setpoint": Constant(r), "disturbance": dist, "x0": x0}
    a = simulate(ClosedLoop(p, obs, les, **loop_args), HORIZON, DT)
    b = simulate(ClosedLoop(p, obs, ges, **loop_args), HORIZON, DT)
    assert np.max(np.abs(a.u)) > 1.0
    assert _max_u_difference(a, b) < TOL * max(1.0, np.max(np.abs(a.u)))


def test_equivalence_through_scenario_files() -> None:
    """The same identity built from the shipped example1.yaml by editing its dict.

    The proposed controller with ``reaching_phase_elimination: false`` against an EGESOBC whose
    ``state_feedback`` is given as ``{surface, k_s}``, same observer spec (k_d auto, poles -5,
    x-hat(0) from the output) and the same d-hat' reading; actuator saturation is kept.
    """
    data = yaml.safe_load((SCENARIOS / "example1.yaml").read_text())
    prop = copy.deepcopy(data["controllers"]["proposed"])
    prop["reaching_phase_elimination"] = False
    data["controllers"] = {
        "smc": prop,
        "bc": {
            "type": "egesobc",
            "state_feedback": {"surface": prop["surface"], "k_s": prop["k_s"]},
            "observer": prop["observer"],
            "compensator": {"remainder": "exact"},
            "disturbance_derivative": prop["disturbance_derivative"],
        },
    }
    data["horizon"] = HORIZON
    data["disturbance"] = {"type": "step", "time": 1.0, "final": 3.0}
    sc = parse_scenario(data, "example1-edited")
    a = simulate(sc.build_loop("smc"), sc.horizon, DT, sc.mode)
    b = simulate(sc.build_loop("bc"), sc.horizon, DT, sc.mode)
    assert np.any(a.saturated)  # saturation is exercised and applied identically
    assert _max_u_difference(a, b) < TOL
