"""Extended state observer (eq. 4, 7-8): matrices, exact ZOH step, estimate readings.

Truth used here
---------------
* Eq. 8 written out: A_g = [[A, Bf, 0], [0, 0, 1], [0, 0, 0]] (chain of integrators after d),
  B_g = [Bu; 0], C_g = [C, 0].
* The ZOH step with u and y held over dt must equal integrating the continuous observer
  x_g' = (A_g - L C_g) x_g + B_g u + L y with those constant inputs; here by RK4 with 1000 tiny
  steps (error ~ (h |lambda|)^4, far below 1e-10), a method independent of expm.
* The rate reading of d-hat' is the time derivative of the d-hat component of the observer
  state, i.e. row n of x_g' = z[n+1] + L[n] (y - C x-hat); the observer_state reading is z[n+1].
"""

from __future__ import annotations

import numpy as np
import pytest

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.integrators import rk4_step
from egeso_smc_ros.core.observer import Estimate, ExtendedStateObserver, extended_matrices


def test_extended_matrices_example1_kd1() -> None:
    """x_g = [x1, x2, d, d']: written out from eq. 31-32 and eq. 8."""
    Ag, Bg, Cg = extended_matrices(plants.example1(), 1)
    np.testing.assert_array_equal(
        Ag, [[0.0, 1.0, 1.0, 0.0], [-2.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    )
    np.testing.assert_array_equal(Bg, [[0.0], [1.0], [0.0], [0.0]])
    np.testing.assert_array_equal(Cg, [[1.0, 0.0, 0.0, 0.0]])


def test_extended_matrices_geso_kd0() -> None:
    """k_d = 0 (GESO, eq. 4): one extra state d with d' = 0."""
    p = plants.example2()
    Ag, _, _ = extended_matrices(p, 0)
    assert Ag.shape == (4, 4)
    np.testing.assert_array_equal(Ag[:3, :3], p.A)
    np.testing.assert_array_equal(Ag[:3, 3], p.Bf[:, 0])
    np.testing.assert_array_equal(Ag[3], 0.0)


def _rk4_hold(
    obs: ExtendedStateObserver, z: np.ndarray, u: float, y: float, dt: float, n: int = 1000
) -> np.ndarray:
    h = dt / n
    for k in range(n):
        z = rk4_step(lambda t, z: obs.derivative(z, u, y), k * h, z, h)
    return z


@pytest.mark.parametrize(("name", "k_d"), [("example1", 1), ("example2", 1), ("example2", 0), ("slfm", 1)])
@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_zoh_step_equals_integrating_the_continuous_observer(name: str, k_d: int, dt: float) -> None:
    """step(z, u, y, dt) == RK4 integration of eq. 7 with u and y held."""
    p = plants.preset(name)
    ng = p.n + 1 + k_d
    fast = 60.0 if name == "slfm" else 5.0
    obs = ExtendedStateObserver(p, k_d, poles=-np.linspace(fast / 3, fast, ng))
    rng = np.random.default_rng(7)
    z = rng.normal(size=ng)
    u, y = 0.7, -0.3
    stepped = obs.step(z, u, y, dt)
    integrated = _rk4_hold(obs, z, u, y, dt)
    scale = max(1.0, float(np.max(np.abs(integrated))))
    np.testing.assert_allclose(stepped, integrated, rtol=0, atol=1e-10 * scale)
    # The cached discretisation must not be reused for another dt.
    np.testing.assert_allclose(
        obs.step(z, u, y, dt / 2), _rk4_hold(obs, z, u, y, dt / 2), rtol=0, atol=1e-10 * scale
    )


def test_estimate_readings() -> None:
    """observer_state -> z[n+1]; estimate_rate -> z[n+1] + L[n] (y - C x-hat) = (x_g')[n]."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * 4)
    n = p.n
    z = np.array([0.4, -1.2, 2.5, 0.8])
    y, u = 1.1, 3.0
    est = obs.estimate(z, y)
    np.testing.assert_array_equal(est.x_hat, z[:n])
    np.testing.assert_array_equal(est.d_hat, z[n:])
    assert est.disturbance_derivative("observer_state") == z[n + 1]
    innovation = y - z[0]
    assert est.disturbance_derivative("estimate_rate") == pytest.approx(
        z[n + 1] + obs.L[n, 0] * innovation, rel=1e-14
    )
    assert est.disturbance_derivative("estimate_rate") == pytest.approx(obs.derivative(z, u, y)[n], rel=1e-12)
    # Without innovation the two readings coincide.
    est0 = obs.estimate(z, float(z[0]))
    assert est0.disturbance_derivative("estimate_rate") == pytest.approx(
        est0.disturbance_derivative("observer_state")
    )


def test_estimate_readings_geso() -> None:
    """k_d = 0: no d' state (observer_state reads 0), the rate is L[n] (y - C x-hat)."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    z = np.array([0.4, -1.2, 2.5])
    est = obs.estimate(z, 1.0)
    assert est.disturbance_derivative("observer_state") == 0.0
    assert est.disturbance_derivative("estimate_rate") == pytest.approx(obs.L[2, 0] * (1.0 - 0.4), rel=1e-14)
    assert est.disturbance_derivative("estimate_rate") == pytest.approx(
        obs.derivative(z, 0.0, 1.0)[2], rel=1e-12
    )


def test_unknown_reading_is_refused() -> None:
    """A reading other than observer_state / estimate_rate names the field."""
    with pytest.raises(ConfigurationError, match="disturbance_derivative"):
        Estimate(np.zeros(2), np.zeros(2), 0.0).disturbance_derivative("numeric")


def test_observer_converges_to_a_constant_disturbance_open_loop() -> None:
    """Linear Example 1 resting at its equilibrium under u = 1, w = 2; observer started at 0.

    The plant's equilibrium solves A x + Bu u + Bf w = 0, so y is truly constant and the ZOH
    step is exact; the estimation error then decays with all four poles at -5 (t^3 e^{-5t}), so
    after 8 s x-hat = x and d-hat = w, d-hat' = 0 to ~1e-10.
    """
    p0 = plants.example1()
    p = plants.LinearPlant(p0.A, p0.Bu, p0.Bf, p0.C)
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * 4)
    x_ss = np.linalg.solve(p.A, -(p.Bu[:, 0] * 1.0 + p.Bf[:, 0] * 2.0))
    # By hand: x1' = x2 + w = 0 gives x2 = -2; x2' = -2 x1 - x2 + u = 0 gives x1 = 1.5.
    np.testing.assert_allclose(x_ss, [1.5, -2.0], atol=1e-14)
    x, z, dt = x_ss.copy(), obs.initial_state(), 1e-3
    for k in range(8000):
        z = obs.step(z, 1.0, p.output(x), dt)
        x = rk4_step(lambda t, x: p.derivative(x, 1.0, 2.0), k * dt, x, dt)
    np.testing.assert_allclose(x, x_ss, atol=1e-12)
    np.testing.assert_allclose(z[:2], x_ss, atol=1e-8)
    assert z[2] == pytest.approx(2.0, abs=1e-8)
    assert abs(z[3]) < 1e-8


def test_initial_state_and_bad_arguments() -> None:
    """x-hat(0) fills the plant part only; wrong length, negative k_d or bad gain shape raise."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * 4)
    np.testing.assert_array_equal(obs.initial_state([1.0, 2.0]), [1.0, 2.0, 0.0, 0.0])
    np.testing.assert_array_equal(obs.initial_state(), np.zeros(4))
    with pytest.raises(ConfigurationError, match=r"observer\.initial_state"):
        obs.initial_state([1.0, 2.0, 3.0])
    with pytest.raises(ConfigurationError, match=r"observer\.k_d"):
        ExtendedStateObserver(p, -1, poles=[-5.0] * 2)
    with pytest.raises(ConfigurationError, match=r"observer\.gain"):
        ExtendedStateObserver(p, 1, gain=[1.0, 2.0, 3.0])


@pytest.mark.parametrize(("name", "k_d"), [("example1", 1), ("slfm", 1)])
def test_foh_step_equals_integrating_with_a_ramped_output(name: str, k_d: int) -> None:
    """measurement_hold = foh: y ramps linearly from y_k to y_(k+1) over the period; compare with
    RK4 of eq. 7 driven by that ramp (1000 substeps)."""
    p = plants.preset(name)
    ng = p.n + 1 + k_d
    fast = 60.0 if name == "slfm" else 5.0
    obs = ExtendedStateObserver(p, k_d, poles=-np.linspace(fast / 3, fast, ng), measurement_hold="foh")
    z0 = np.random.default_rng(3).normal(size=ng)
    u, y0, y1, dt = -0.4, 0.2, 0.9, 1e-2
    stepped = obs.step(z0, u, y0, dt, y_next=y1)
    z, n_sub = z0.copy(), 1000
    h = dt / n_sub
    for k in range(n_sub):
        z = rk4_step(lambda t, z: obs.derivative(z, u, y0 + (y1 - y0) * t / dt), k * h, z, h)
    np.testing.assert_allclose(stepped, z, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(z)))))
    # With a constant y the two holds coincide.
    zoh = ExtendedStateObserver(p, k_d, gain=obs.L)
    np.testing.assert_allclose(obs.step(z0, u, y0, dt, y_next=y0), zoh.step(z0, u, y0, dt), atol=1e-12)


def test_measurement_hold_validation() -> None:
    """Unknown hold names the field; FOH without the next sample is refused."""
    p = plants.example1()
    with pytest.raises(ConfigurationError, match=r"observer\.measurement_hold"):
        ExtendedStateObserver(p, 0, poles=[-5.0] * 3, measurement_hold="linear")
    foh = ExtendedStateObserver(p, 0, poles=[-5.0] * 3, measurement_hold="foh")
    with pytest.raises(ConfigurationError, match="y_next"):
        foh.step(np.zeros(3), 0.0, 0.0, 1e-3)
