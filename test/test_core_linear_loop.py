"""The linear closed loop of a design on a plant (core/linear_loop.py).

Truth used here
---------------
* Separation principle: on the plant the observer was designed on, the loop in the coordinates
  (x, estimation error) is block triangular, so its poles are eig(A + Bu Kx), the observer poles
  placed (eq. 7-8) and the EGESOBC compensator's eig(phi); for the sliding-mode laws Kx is
  -(c Bu)^-1 (c A + k_s c), whose poles are the sliding poles and -k_s.
* The simulations themselves: without saturation and with zero inputs the continuous run is
  X(t) = expm(M t) X(0) (RK4 at 1 ms agrees to ~1e-10), and one sample of the sampled run is
  S_(k+1) = Phi S_k (the plant's RK4 step against the exact ZOH: O(dt^5)), with a sensor delay
  too.
* LESOSMC with sat: inside the boundary layer the law is linear with slope eta / phi.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.linear_loop import census, decay_rates, is_stable, linear_loop
from egeso_smc_ros.core.plant import Saturation
from egeso_smc_ros.core.profiles import Constant
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.sensor import Sensor
from egeso_smc_ros.core.simulation import ClosedLoop, simulate


def _free_loop(key: str, x0: list[float], scenario: str = "slfm") -> ClosedLoop:
    """The scenario's design with saturation off, r = 0, w = 0, from x0 (x-hat(0) = 0)."""
    sc = load_scenario(scenario)
    loop = sc.build_loop(key)
    loop.controller.saturation = Saturation()
    return ClosedLoop(loop.plant, loop.observer, loop.controller, Constant(0.0), Constant(0.0), np.array(x0))


def _sorted(p: np.ndarray) -> np.ndarray:
    return p[np.lexsort((np.round(p.imag, 6), np.round(p.real, 6)))]


@pytest.mark.parametrize("key", ["gesobc", "egesobc", "proposed", "proposed_paper_gain"])
def test_nominal_poles_are_controller_observer_and_compensator_poles(key: str) -> None:
    loop = _free_loop(key, [0.0] * 4)
    plant, ctrl, obs = loop.plant, loop.controller, loop.observer
    Kx = getattr(ctrl, "Kx", None)
    if Kx is None:  # sliding mode: the equivalent state feedback
        c = ctrl.surface.c[0]
        Kx = -(c @ plant.A + ctrl.k_s * c) / ctrl.surface.c_bu
    want = [np.linalg.eigvals(plant.A + plant.Bu @ Kx[None, :]), np.linalg.eigvals(obs.F)]
    if getattr(ctrl, "compensator", None) is not None and ctrl.compensator.order:
        want.append(np.linalg.eigvals(ctrl.compensator.phi))
    want = np.concatenate(want)
    got = linear_loop(loop).poles(plant)
    # Repeated poles (-30 twice) split by ~sqrt(eps) x scale: compare at that precision.
    np.testing.assert_allclose(_sorted(got), _sorted(want), rtol=0, atol=1e-5 * np.abs(want).max())


def test_proposed_nominal_poles_are_the_sliding_poles_and_the_designed_observer() -> None:
    """eq. 43's c has the sliding poles -7.784, -8.351 ± 12.796j; k_s = 30; observer -20..-60."""
    got = _sorted(linear_loop(_free_loop("proposed", [0.0] * 4)).poles(load_scenario("slfm").plant))
    want = _sorted(
        np.array([-7.7843, -8.3515 + 12.7961j, -8.3515 - 12.7961j, -30, -20, -25, -30, -40, -50, -60])
    )
    np.testing.assert_allclose(got, want, atol=1e-3)


@pytest.mark.parametrize("key", ["gesobc", "egesobc", "proposed"])
def test_continuous_matrix_is_the_unsaturated_simulation(key: str) -> None:
    loop = _free_loop(key, [0.05, 0.01, 0.0, 0.0])
    res = simulate(loop, 0.3, 1e-3)
    lin = linear_loop(loop)
    M = lin.matrix(loop.plant)
    X0 = np.concatenate([res.x[0], res.z[0], np.zeros(lin.p)])
    for k in (50, 150, 300):
        X = scipy.linalg.expm(M * res.t[k]) @ X0
        # RK4 at 1 ms on the fast observer modes: ~1e-7 of the scale; a wrong entry is O(1).
        np.testing.assert_allclose(X[: lin.n], res.x[k], rtol=0, atol=1e-6 * np.abs(res.x).max())
        np.testing.assert_allclose(
            X[lin.n : lin.n + lin.ng], res.z[k], rtol=0, atol=1e-6 * np.abs(res.z).max()
        )


@pytest.mark.parametrize(("key", "x0"), [("gesobc", 0.1), ("proposed", 0.1), ("lesosmc", 1e-5)])
def test_sampled_matrix_is_one_sample_of_the_sampled_simulation(key: str, x0: float) -> None:
    """LESOSMC starts small enough for sigma to stay inside its boundary layer (linear there)."""
    loop = _free_loop(key, [x0, 0.2 * x0, 0.0, 0.0])
    res = simulate(loop, 0.05, 1e-3, mode="sampled")
    if key == "lesosmc":
        assert np.max(np.abs(res.sigma)) < loop.controller.boundary_layer
    Phi = linear_loop(loop).sampled_matrix(loop.plant, 1e-3)
    S = np.hstack([res.x, res.z])
    np.testing.assert_allclose(S[1:], S[:-1] @ Phi.T, rtol=0, atol=1e-8 * np.abs(S).max())


def test_sampled_matrix_with_a_transport_delay() -> None:
    """The observer sees y two samples late: the state carries y_(k-1), y_(k-2)."""
    loop = _free_loop("proposed", [0.1, 0.02, 0.0, 0.0])
    res = simulate(loop, 0.05, 1e-3, mode="sampled", sensor=Sensor(delay_samples=2))
    Phi = linear_loop(loop).sampled_matrix(loop.plant, 1e-3, delay_samples=2)
    y = res.x[:, 0]
    lag1, lag2 = np.r_[y[0], y[:-1]], np.r_[y[0], y[0], y[:-2]]  # the sensor starts filled with y(0)
    S = np.hstack([res.x, res.z, lag1[:, None], lag2[:, None]])
    np.testing.assert_allclose(S[3:], S[2:-1] @ Phi.T, rtol=0, atol=1e-8 * np.abs(S).max())
    # A delay costs phase: with 2 ms the paper's design (its fast d-hat rate) is unstable.
    rate = decay_rates(np.linalg.eigvals(Phi)[None], 1e-3)[0]
    rate0 = decay_rates(np.linalg.eigvals(linear_loop(loop).sampled_matrix(loop.plant, 1e-3))[None], 1e-3)[0]
    assert rate0 < 0 < rate


def test_lesosmc_sat_is_linearised_and_sign_is_left_out() -> None:
    sc = load_scenario("slfm")
    loop = sc.build_loop("lesosmc")
    lin = linear_loop(loop)
    assert lin.switching == "sat"
    # The boundary layer adds eta / phi to k_s: the surface pole moves from -30 to -(30 + 100).
    poles = lin.poles(sc.plant)
    assert np.min(np.abs(poles + 130.0)) < 1e-6
    loop.controller.switching = "sign"
    assert linear_loop(loop).switching == "sign"
    assert np.min(np.abs(linear_loop(loop).poles(sc.plant) + 30.0)) < 1e-4


def test_census_of_many_plants_is_each_plants_own_loop() -> None:
    sc = load_scenario("slfm_robustness")
    u = sc.uncertainty
    assert u is not None
    draws = u.draws(0, 30)
    arr = u.arrays(draws)
    lin = linear_loop(sc.build_loop("proposed"))
    rate, stable = census(lin, arr.A, arr.Bu, arr.C)
    for k, d in enumerate(draws):
        own = np.max(np.linalg.eigvals(lin.matrix(u.plant(d))).real)
        assert rate[k] == pytest.approx(own, rel=1e-9, abs=1e-9)
        assert stable[k] == (own < 0)
    assert stable.any() and not stable.all()  # the paper's design: both kinds among 30 draws
    rate_s, stable_s = census(lin, arr.A, arr.Bu, arr.C, dt=1e-3)
    assert (stable_s == stable).all()  # 1 kHz sampling changes no verdict here
    slow = np.abs(rate) < 10.0  # well below the sample rate, sampling moves a pole little
    np.testing.assert_allclose(rate_s[slow], rate[slow], rtol=0.05)


def test_stability_verdicts_and_bad_input() -> None:
    assert is_stable(np.array([-1.0, -2.0 + 3j, -2.0 - 3j]))
    assert not is_stable(np.array([-1.0, 1e-12j, -1e-12j]))  # marginal counts as unstable
    assert not is_stable(np.array([0.5, 1.0 + 0j]), dt=1e-3)
    assert is_stable(np.array([0.5, 0.999]), dt=1e-3)
    lin = linear_loop(load_scenario("slfm").build_loop("gesobc"))
    with pytest.raises(ConfigurationError, match="plants"):
        lin.matrices(np.zeros((2, 3, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ConfigurationError, match="step"):
        lin.sampled_matrices(np.zeros((1, 4, 4)), np.zeros((1, 4)), np.zeros((1, 4)), 0.0)
