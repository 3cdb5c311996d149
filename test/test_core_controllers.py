"""Controller laws: reaching-phase elimination (eq. 24), closed-form nominal responses, limits.

Truth used here
---------------
* Eq. 24 itself: sigma*(t) = sigma(t) - sigma(0) e^{-alpha t}, hence sigma*(0) = 0 whatever
  sigma(0) is; for Example 1's proposed scenario x-hat(0) = [y(0), 0], d-hat(0) = 0 and
  sigma(0) = c1 y(0) = 20.
* Nominal closed-form response of Example 1 (linear plant, w = 0, observer started at the true
  state so the estimates are exact): sigma = c1 x1 + x2 = c1 y + y', and the law imposes
  sigma* ' = -k_s sigma* with sigma*(0) = 0, so sigma(t) = sigma0 e^{-alpha t} and
  y(t) = y0 e^{-c1 t} + sigma0 (e^{-alpha t} - e^{-c1 t}) / (c1 - alpha). Without reaching-phase
  elimination sigma(t) = sigma0 e^{-k_s t} and alpha is replaced by k_s.
* LESOSMC's reaching law sigma' = -k_s sigma - eta sign(sigma) reaches sigma = 0 in finite time
  t_r = ln(1 + k_s |sigma0| / eta) / k_s.
* Saturation is a clip: u = min(max(u_raw, lower), upper).
"""

from __future__ import annotations

import numpy as np
import pytest

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.compensator import synthesize_compensator
from egeso_smc_ros.core.controllers import EGESOBC, EGESOSMC, LESOSMC
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.observer import Estimate, ExtendedStateObserver
from egeso_smc_ros.core.plant import Saturation
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, simulate
from egeso_smc_ros.core.surface import explicit_surface, output_surface

C1, KS, ALPHA = 20.0, 5.0, 4.5


def _linear_example1() -> plants.LinearPlant:
    p = plants.example1()
    return plants.LinearPlant(p.A, p.Bu, p.Bf, p.C)


def test_example1_proposed_scenario_reaching_phase_elimination() -> None:
    """sigma(0) = 20, sigma*(0) = 0, sigma - sigma* = 20 e^{-4.5 t} and sigma* dies out."""
    sc = load_scenario("example1")
    res = simulate(sc.build_loop("proposed"), 5.0, 1e-3, sc.mode)  # the disturbance starts at 6 s
    assert res.y[0] == pytest.approx(1.0)
    assert res.sigma[0] == pytest.approx(C1 * res.y[0], rel=1e-12)
    assert abs(res.sigma_star[0]) < 1e-12
    np.testing.assert_allclose(res.sigma - res.sigma_star, 20.0 * np.exp(-ALPHA * res.t), rtol=0, atol=1e-10)
    peak = np.max(np.abs(res.sigma_star))
    late = np.max(np.abs(res.sigma_star[res.t >= 4.0]))
    assert peak > 1.0  # the estimation transient does disturb sigma* ...
    assert late < 1e-3 * peak  # ... but it decays


def test_without_elimination_sigma_star_is_sigma() -> None:
    """reaching_phase_elimination = false: sigma* = sigma, so sigma*(0) = sigma(0) = 20."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * 4)
    ctrl = EGESOSMC(p, output_surface(p, C1), KS, ALPHA, reaching_phase_elimination=False)
    res = simulate(ClosedLoop(p, obs, ctrl, x0=[1.0, 0.0], x_hat0=[1.0, 0.0]), 0.5, 1e-3)
    assert res.sigma_star[0] == pytest.approx(20.0)
    np.testing.assert_array_equal(res.sigma, res.sigma_star)


@pytest.mark.parametrize("rpe", [True, False])
def test_nominal_proposed_response_closed_form(rpe: bool) -> None:
    """Exact estimates (linear plant, x-hat(0) = x(0), d = 0): y follows the closed form."""
    p = _linear_example1()
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * 4)
    ctrl = EGESOSMC(p, output_surface(p, C1), KS, ALPHA, reaching_phase_elimination=rpe)
    res = simulate(ClosedLoop(p, obs, ctrl, x0=[1.0, 0.0], x_hat0=[1.0, 0.0]), 3.0, 1e-3)
    rate = ALPHA if rpe else KS
    sigma0 = C1 * 1.0
    y = np.exp(-C1 * res.t) + sigma0 * (np.exp(-rate * res.t) - np.exp(-C1 * res.t)) / (C1 - rate)
    np.testing.assert_allclose(res.y, y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.sigma, sigma0 * np.exp(-rate * res.t), rtol=0, atol=1e-8)
    if rpe:
        assert np.max(np.abs(res.sigma_star)) < 1e-8


def test_lesosmc_sign_reaches_the_surface_in_finite_time() -> None:
    """sigma' = -k_s sigma - eta sign(sigma): sigma = 0 at t_r = ln(1 + k_s sigma0/eta)/k_s."""
    p = _linear_example1()
    eta = 4.5
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    ctrl = LESOSMC(p, output_surface(p, C1), KS, eta=eta, switching="sign")
    dt = 1e-4
    res = simulate(ClosedLoop(p, obs, ctrl, x0=[1.0, 0.0], x_hat0=[1.0, 0.0]), 0.8, dt)
    t_reach = np.log(1 + KS * 20.0 / eta) / KS
    # With the discontinuous sign inside the RK4 stages sigma then chatters in a ~1e-4 band
    # instead of crossing zero, so take the closed-form time sigma enters a 1e-3 band.
    band = 1e-3
    t_band = np.log((20.0 + eta / KS) / (band + eta / KS)) / KS
    assert t_reach - t_band < 1e-3
    first = res.t[np.argmax(res.sigma <= band)]
    assert first == pytest.approx(t_band, abs=2 * dt)
    assert np.max(np.abs(res.sigma[res.t > t_reach + 0.01])) < band
    # Before reaching, sigma follows the reaching law's closed form.
    before = res.t < t_reach - 0.01
    want = (20.0 + eta / KS) * np.exp(-KS * res.t[before]) - eta / KS
    np.testing.assert_allclose(res.sigma[before], want, rtol=0, atol=1e-6)


def test_lesosmc_reaching_terms() -> None:
    """sign is the signum; sat is clip(sigma / boundary_layer, -1, 1)."""
    p = plants.example1()
    s = output_surface(p, C1)
    sign = LESOSMC(p, s, KS, eta=1.0, switching="sign")
    sat = LESOSMC(p, s, KS, eta=1.0, switching="sat", boundary_layer=0.1)
    assert [sign.reaching_term(v) for v in (-3.0, 0.0, 0.02)] == [-1.0, 0.0, 1.0]
    assert [sat.reaching_term(v) for v in (-3.0, 0.0, 0.02, 0.5)] == pytest.approx([-1.0, 0.0, 0.2, 1.0])


def test_saturation_is_a_clip_and_is_recorded() -> None:
    """Example 1 proposed (u in [-40, 30]): u = clip(u_raw) and the flag marks the clipped samples."""
    sc = load_scenario("example1")
    res = simulate(sc.build_loop("proposed"), 1.0, 1e-3)
    np.testing.assert_array_equal(res.u, np.clip(res.u_unsaturated, -40.0, 30.0))
    np.testing.assert_array_equal(res.saturated, (res.u_unsaturated < -40.0) | (res.u_unsaturated > 30.0))
    assert np.any(res.saturated)
    sat = Saturation(-1.0, 2.0)
    assert (sat(-5.0), sat(0.5), sat(7.0)) == (-1.0, 0.5, 2.0)
    assert not Saturation().active and sat.active


def test_slfm_surface_and_equivalent_control_divisor() -> None:
    """Eq. 43: c = [5, -24.3847, 1, -0.2] gives c Bu = 72.4593 (1 + 0.2) = 86.95116."""
    s = explicit_surface(plants.slfm(), [5.0, -24.3847, 1.0, -0.2], 1.0)
    assert s.c_bu == pytest.approx(72.4593 * 1.2, rel=1e-12)
    assert s.c_d == 1.0


def test_output_surfaces_of_the_examples() -> None:
    """Output form c = c1 C + C A, c_d = C Bf: Example 1 [c1, 1], 1; Example 2 [0.5, 13.25, 37.5], 0.75."""
    s1 = output_surface(plants.example1(), 20.0)
    np.testing.assert_allclose(s1.c, [[20.0, 1.0]])
    assert s1.c_d == 1.0
    s2 = output_surface(plants.example2(), 50.0)
    np.testing.assert_allclose(s2.c, [[0.5, 13.25, 37.5]])
    assert s2.c_d == 0.75


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"k_s": 0.0}, "k_s"),
        ({"alpha": -1.0}, "alpha"),
        ({"disturbance_derivative": "finite_difference"}, "reading"),
    ],
)
def test_proposed_rejects_bad_parameters(kwargs: dict[str, object], match: str) -> None:
    """Non-positive k_s or alpha, unknown d-hat' reading: ConfigurationError naming it."""
    p = plants.example1()
    args: dict[str, object] = {"k_s": KS, "alpha": ALPHA}
    args.update(kwargs)
    with pytest.raises(ConfigurationError, match=match):
        EGESOSMC(p, output_surface(p, C1), **args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"eta": -1.0}, "eta"),
        ({"switching": "tanh"}, "switching"),
        ({"boundary_layer": 0.0}, "boundary_layer"),
    ],
)
def test_lesosmc_rejects_bad_parameters(kwargs: dict[str, object], match: str) -> None:
    """Negative eta, unknown switching function, non-positive boundary layer."""
    p = plants.example1()
    with pytest.raises(ConfigurationError, match=match):
        LESOSMC(p, output_surface(p, C1), KS, **kwargs)  # type: ignore[arg-type]


def test_egesobc_refuses_a_derivative_the_observer_lacks() -> None:
    """u_g of Example 1 needs d-hat'; a GESO (k_d = 0) read as observer_state has none."""
    p = plants.example1()
    comp = synthesize_compensator(p, [-4.0, -4.0])
    ctrl = EGESOBC(p, [-4.0, -4.0], comp, disturbance_derivative="observer_state")
    est = Estimate(np.zeros(2), np.zeros(1), 0.0)
    with pytest.raises(ConfigurationError, match=r"d-hat\^\(1\)"):
        ctrl.output(0.0, np.zeros(0), est, 0.0)
