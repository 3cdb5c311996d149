"""Fixed-step simulation: RK4 order, continuous vs sampled-data modes, divergence handling.

Truth used here
---------------
* The exact solution of a linear system, x(T) = expm(M T) x(0) (scipy.linalg.expm), against
  which classical RK4 must show fourth-order convergence: halving dt divides the error by
  ~2^4 = 16 (accepted 12...20).
* Simpson's rule, which RK4 reduces to for x' = f(t), is exact for cubics: one step of
  x' = 4 t^3 from 0 to 1 gives exactly 1 (checks the stage times t + h/2, t + h).
* The closed loop "linear plant + GESO + GESOBC" is itself linear, X' = M X with
  M = [[A, Bu K_z], [L C, F + B_g K_z]], u = K_z z, so simulate() can be checked against expm.
* Zero-order hold is a first-order approximation of continuous control: the sampled-data
  trajectory differs from the continuous one by O(dt), so halving dt halves the difference.
* Error-dynamics invariant (eq. 10-11): for an exact model, no disturbance and x-hat(0) = x(0),
  the estimation error obeys an autonomous linear ODE and stays identically zero; a sampled
  observer fed a linearly interpolated y deviates from it only by O(dt^2).
"""

from __future__ import annotations

import warnings
from itertools import pairwise

import numpy as np
import pytest
import scipy.linalg

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.controllers import GESOBC
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.integrators import rk4_step
from egeso_smc_ros.core.observer import ExtendedStateObserver
from egeso_smc_ros.core.profiles import Constant, ExpTransient, Step
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, SimulationResult, simulate

M_OSC = np.array([[0.0, 1.0], [-4.0, -0.4]])  # lightly damped oscillator


def _linear_example1() -> plants.LinearPlant:
    p = plants.example1()
    return plants.LinearPlant(p.A, p.Bu, p.Bf, p.C, name="example1_linear")


def _linear_gesobc_loop(true_plant: plants.LinearPlant | None = None) -> ClosedLoop:
    p = _linear_example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    return ClosedLoop(true_plant or p, obs, GESOBC(p, [-4.0, -4.0]), x0=[1.0, 0.0])


def _rk4_error(dt: float, T: float = 2.0) -> float:
    x0 = np.array([1.0, 0.0])
    x = x0.copy()
    for k in range(round(T / dt)):
        x = rk4_step(lambda t, x: M_OSC @ x, k * dt, x, dt)
    return float(np.linalg.norm(x - scipy.linalg.expm(M_OSC * T) @ x0))


def test_rk4_step_fourth_order_against_expm() -> None:
    """Error ratio for dt = 0.1 -> 0.05 -> 0.025 is ~16."""
    e = [_rk4_error(dt) for dt in (0.1, 0.05, 0.025)]
    assert e[0] > 1e-6  # well above round-off, in the asymptotic regime
    for coarse, fine in pairwise(e):
        assert 12.0 < coarse / fine < 20.0


def test_rk4_step_exact_for_cubic_quadrature() -> None:
    """x' = 4 t^3, x(0) = 0: one step of h = 1 gives x(1) = 1 exactly (Simpson)."""
    x = rk4_step(lambda t, x: np.array([4.0 * t**3]), 0.0, np.zeros(1), 1.0)
    assert x[0] == pytest.approx(1.0, abs=1e-15)
    # And the time argument is honoured when the step does not start at 0.
    x = rk4_step(lambda t, x: np.array([4.0 * t**3]), 1.0, np.zeros(1), 1.0)
    assert x[0] == pytest.approx(2.0**4 - 1.0, abs=1e-13)


def test_simulate_loop_is_fourth_order_on_a_linear_closed_loop() -> None:
    """simulate() (continuous mode) against expm of the closed-loop matrix of plant + GESO + GESOBC."""
    loop = _linear_gesobc_loop()
    p, obs, ctrl = loop.plant, loop.observer, loop.controller
    Kz = np.concatenate([ctrl.Kx, [ctrl.Kf]])[None, :]
    M = np.block([[p.A, p.Bu @ Kz], [obs.L @ p.C, obs.F + obs.Bg @ Kz]])
    T = 1.0
    exact = scipy.linalg.expm(M * T) @ np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    errors = []
    for dt in (0.04, 0.02, 0.01):
        res = simulate(loop, T, dt)
        assert res.t[-1] == pytest.approx(T)
        errors.append(float(np.linalg.norm(np.concatenate([res.x[-1], res.z[-1]]) - exact)))
    assert errors[0] > 1e-6
    for coarse, fine in pairwise(errors):
        assert 12.0 < coarse / fine < 20.0


def test_result_grid_and_records() -> None:
    """Samples at t_k = k dt, k = 0..T/dt; y = C x, e = y - r, d = d_int(x) + w recorded."""
    sc = load_scenario("example1")
    loop = sc.build_loop("gesobc")
    loop.disturbance = Step(0.2, 3.0)
    res = simulate(loop, 0.5, 1e-3)
    assert len(res.t) == 501
    np.testing.assert_allclose(res.t, np.arange(501) * 1e-3, atol=1e-12)
    np.testing.assert_allclose(res.y, res.x @ loop.plant.C[0], atol=1e-12)
    np.testing.assert_allclose(res.e, res.y - res.r)
    np.testing.assert_allclose(res.d, np.exp(res.x[:, 0]) + res.w, rtol=1e-12)
    assert np.all(res.w[res.t < 0.2] == 0.0) and np.all(res.w[res.t >= 0.2] == 3.0)
    np.testing.assert_allclose(res.x[0], sc.x0)


def _max_diffs(loop: ClosedLoop, dt: float, horizon: float) -> float:
    rc = simulate(loop, horizon, dt, "continuous")
    rs = simulate(loop, horizon, dt, "sampled")
    assert rc.diverged_at is None and rs.diverged_at is None
    return float(np.max(np.abs(rc.y - rs.y)))


@pytest.mark.parametrize(
    ("name", "key"),
    [("example1", "gesobc"), ("example1", "egesobc"), ("example1", "proposed"), ("example2", "proposed")],
)
def test_sampled_and_continuous_agree_to_first_order(name: str, key: str) -> None:
    """|y_continuous - y_sampled| is small at dt = 1 ms and halves at 0.5 ms (ratio 1.5...3).

    The disturbance is moved to t = 1 s so that a 2 s run contains both the initial transient
    and the disturbance response.
    """
    sc = load_scenario(name)
    loop = sc.build_loop(key)
    loop.disturbance = Step(1.0, 3.0) if name == "example1" else ExpTransient(1.0, 5.0, 2.0)
    d1 = _max_diffs(loop, 1e-3, 2.0)
    d2 = _max_diffs(loop, 5e-4, 2.0)
    assert d1 < 0.02
    assert 1.5 <= d1 / d2 <= 3.0


def test_slfm_proposed_sampled_and_continuous_agree_to_first_order() -> None:
    """Same O(dt) agreement for the shipped SLFM proposed controller (the ROS nodes' loop).

    This needs the observers' first-order hold of y (``measurement_hold: foh`` in slfm.yaml):
    with a zero-order hold the high-gain EGESO (L up to 1.3e6) turns the dt/2 lag of y into a
    spurious d-hat' of ~40, a 0.26 rad gap at 1 kHz that shrinks only ~1.4x per halving.
    """
    loop = load_scenario("slfm").build_loop("proposed")
    assert loop.observer.measurement_hold == "foh"
    d1 = _max_diffs(loop, 1e-3, 2.0)
    d2 = _max_diffs(loop, 5e-4, 2.0)
    assert d1 < 0.02
    assert 1.5 <= d1 / d2 <= 3.0


def _estimation_error_run(mode: str, dt: float = 1e-3) -> SimulationResult:
    """SLFM, linear, no disturbance at all, x-hat(0) = x(0) = 0: the true d is 0 throughout."""
    loop = load_scenario("slfm").build_loop("proposed")
    loop.disturbance = Constant(0.0)
    return simulate(loop, 1.0, dt, mode)


def test_continuous_observer_error_stays_zero_without_disturbance() -> None:
    """Continuous mode keeps x-hat = x and d-hat = 0 to round-off (error ODE with zero start)."""
    res = _estimation_error_run("continuous")
    assert np.max(np.abs(res.x_hat - res.x)) < 1e-9
    assert np.max(np.abs(res.d_hat)) < 1e-6
    assert np.max(np.abs(res.d_hat_rate)) < 1e-6


def test_sampled_observer_bias_is_second_order_with_foh() -> None:
    """Sampled mode with the first-order hold of y: the spurious d-hat (true d = 0) is the
    observer's reaction to the interpolation error of y, O(dt^2): it drops ~4x per halving."""
    b1 = float(np.max(np.abs(_estimation_error_run("sampled", 1e-3).d_hat)))
    b2 = float(np.max(np.abs(_estimation_error_run("sampled", 5e-4).d_hat)))
    assert b1 < 2e-3
    assert 3.0 <= b1 / b2 <= 5.0


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_divergence_stops_the_run_without_overflow(mode: str) -> None:
    """Controller designed for Bu, true plant has -20 Bu: positive feedback, exponential growth.

    The run must stop at a finite time with ``diverged_at`` set, all recorded samples finite,
    and no exception or numpy overflow warning on the way.
    """
    p = _linear_example1()
    wrong = plants.LinearPlant(p.A, -20.0 * p.Bu, p.Bf, p.C)
    loop = _linear_gesobc_loop(wrong)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(loop, 5.0, 1e-3, mode)
    assert res.diverged_at is not None
    assert 0.0 < res.diverged_at < 5.0
    assert res.t[-1] < res.diverged_at
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u))
    assert np.max(np.abs(res.x)) > 1e6  # it really was running away


@pytest.mark.parametrize(
    ("mode", "engine"), [("continuous", "generic"), ("continuous", "affine"), ("sampled", "auto")]
)
def test_divergence_with_exponential_internal_disturbance_is_silent(mode: str, engine: str) -> None:
    """Example 1 preset (d = exp(x1) + w) with a huge disturbance: stops cleanly too.

    exp(x1) overflows (x1 > 709) long before the 1e12 divergence bound; the run must still stop
    at the divergence check with ``diverged_at`` set and no numpy warning escaping, in every
    engine and mode.
    """
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    loop = ClosedLoop(p, obs, GESOBC(p, [-4.0, -4.0]), disturbance=Constant(1e3), x0=[1.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(loop, 2.0, 1e-3, mode, engine=engine)
    assert res.diverged_at is not None
    assert 0.0 < res.diverged_at < 2.0
    assert res.t[-1] < res.diverged_at
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u))


@pytest.mark.parametrize("substeps", [1, 4])
def test_sampled_plant_overflow_is_silent(substeps: int) -> None:
    """Several RK4 substeps per sample: exp(x1) overflows inside one sample period, silently."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    loop = ClosedLoop(p, obs, GESOBC(p, [-4.0, -4.0]), disturbance=Constant(1e3), x0=[1.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(loop, 2.0, 1e-3, "sampled", plant_substeps=substeps)
    assert res.diverged_at is not None
    assert np.all(np.isfinite(res.x))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "discrete"}, "mode"),
        ({"dt": 0.0}, "step"),
        ({"dt": float("nan")}, "step"),
        ({"horizon": -1.0}, "horizon"),
        ({"horizon": float("inf")}, "horizon"),
        ({"plant_substeps": 0}, "plant_substeps"),
    ],
)
def test_simulate_rejects_bad_arguments(kwargs: dict[str, object], match: str) -> None:
    """Bad mode, step, horizon or substeps: one ConfigurationError naming it."""
    args: dict[str, object] = {"horizon": 1.0, "dt": 1e-3, "mode": "continuous", "plant_substeps": 1}
    args.update(kwargs)
    with pytest.raises(ConfigurationError, match=match):
        simulate(_linear_gesobc_loop(), **args)  # type: ignore[arg-type]


def test_non_finite_initial_state_is_refused() -> None:
    """x(0) with a NaN is refused before the run starts."""
    loop = _linear_gesobc_loop()
    loop.x0 = np.array([np.nan, 0.0])
    with pytest.raises(ConfigurationError, match="initial_state"):
        simulate(loop, 0.1, 1e-3)


@pytest.mark.parametrize("substeps", [1, 3])
def test_sampled_plant_linear_step_is_the_stage_wise_rk4(substeps: int) -> None:
    """Without an internal term the plant steps by the RK4 polynomial (core/sampled.py): the same
    numbers, to rounding, as the stage-wise integrators.rk4_step over the same substeps (a second
    method), including a period of another length (a late real-time sample)."""
    from egeso_smc_ros.core.sampled import SampledPlant

    plant = load_scenario("slfm").plant
    assert plant.internal.function == "none"
    rng = np.random.default_rng(3)
    fast = SampledPlant(plant, rng.normal(size=plant.n), substeps)
    assert fast.linear
    x = fast.x.copy()
    for k in range(200):
        u, w, dt = rng.normal(), rng.normal(), 1e-3 if k % 50 else 3e-3
        h = dt / substeps
        for _ in range(substeps):
            x = rk4_step(lambda _t, xs, u=u, w=w: plant.derivative(xs, u, w), 0.0, x, h)
        fast.step(u, w, dt)
        np.testing.assert_allclose(fast.x, x, rtol=1e-12, atol=1e-12 * np.max(np.abs(x)))


def test_rk4_linear_matrices_are_exp_to_fourth_order() -> None:
    """M and N of one RK4 step against exp(hA) and integral_0^h exp(sA) ds (block expm): the
    error shrinks by 2^5 when h halves (local error O(h^5))."""
    from egeso_smc_ros.core.sampled import rk4_linear_matrices

    A = load_scenario("slfm").plant.A
    n = A.shape[0]

    def errors(h: float) -> tuple[float, float]:
        block = np.zeros((2 * n, 2 * n))
        block[:n, :n], block[:n, n:] = A, np.eye(n)
        E = scipy.linalg.expm(block * h)
        M, N = rk4_linear_matrices(A, h)
        return float(np.max(np.abs(M - E[:n, :n]))), float(np.max(np.abs(N - E[:n, n:])))

    (m1, n1), (m2, n2) = errors(2e-3), errors(1e-3)
    assert 25 < m1 / m2 < 40 and 25 < n1 / n2 < 40, (m1 / m2, n1 / n2)
