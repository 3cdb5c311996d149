"""The affine RK4 engine (RK4 by projections) against the per-stage reference loop.

Truth used here
---------------
* The definition of classical RK4 (MATLAB's ode4): stages X_1 = X, X_2 = X + h/2 k_1,
  X_3 = X + h/2 k_2, X_4 = X + h k_3, k_i = M X_i + f_i, step X + h/6 (k_1 + 2 k_2 + 2 k_3 + k_4).
  Written out here on a random linear system with given stage forcings f_i, it must equal the
  engine's closed form X_{k+1} = Phi_4 X + G [u; e] and its stage projections P X_i (R1-R4 of
  ``affine_rk4``), and Phi_4 must equal the polynomial I + hM + ... + (hM)^4/24.
* ``simulate(engine="generic")``: the per-stage loop that evaluates plant, observer and
  controller at every stage. It is the reference implementation; the affine engine must give
  the same records to round-off, for every controller of every shipped scenario. Round-off
  means 1e-9 of each array's (column's) scale; the observed gap is ~1e-13...1e-10, the size
  by which the reference itself moves when x(0) is perturbed by 1e-16. sigma* = sigma - g(t)
  is compared on the scale of sigma: it is a difference of two O(sigma(0)) numbers that cancel
  to O(1e-5) by design (eq. 24), so its own scale says nothing about round-off.
* LESOSMC with ``sign`` switching is discontinuous in sigma: a round-off difference flips
  s(sigma) only if a stage sigma lies within ~1e-13 of zero. In the runs here (sigma crosses
  zero tens of times; on the SLFM with ``sign`` the smallest sampled |sigma| is ~5e-7) that
  does not happen, so the records agree as for the continuous laws, and the signs of sigma and
  the saturated sample indices are compared exactly.
* numpy's scalar ``sign``/``clip`` and the plant's ``INTERNAL_TERMS``: the engine's plain-float
  versions must give the same values (bit-identical for sign/clip, to 1 ulp for math.exp/tanh/sin
  against numpy's).
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.affine_rk4 import (
    SCALAR_INTERNAL_TERMS,
    AffineLoop,
    affine_engine_problem,
    rk4_tables,
    sample_times,
    scalar_internal_term,
    scalar_reaching_term,
)
from egeso_smc_ros.core.controllers import EGESOSMC, GESOBC, LESOSMC, AffineLaw, Controller
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.observer import Estimate, ExtendedStateObserver
from egeso_smc_ros.core.profiles import Constant, ExpTransient, Profile, Pulse, Step
from egeso_smc_ros.core.sampled import sample_time
from egeso_smc_ros.core.scenario import build_controller, load_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, SimulationResult, simulate
from egeso_smc_ros.core.surface import output_surface

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "config" / "scenarios"
SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
CASES = [(name, key) for name in SCENARIOS for key in load_scenario(name).controllers]
RTOL = 1e-9
#: Short runs: the scenario's disturbance moved to DISTURBANCE_AT (the start is kept, so
#: Example 1's early saturation is in), over this horizon; other scenarios run in full.
SHORT_HORIZON = {"example1": 2.0, "example2": 3.0, "slfm": 2.5}
DISTURBANCE_AT = 1.0
FIELDS_EXACT = ("t", "r", "w")
FIELDS_BY_COLUMN = ("x", "z")
FIELDS_SCALED = ("y", "d", "u", "u_unsaturated", "d_hat_rate")


def _shifted(profile: Profile, start: float) -> Profile | None:
    """``profile`` with its onset moved to ``start`` (``None`` for an unknown shape)."""
    if isinstance(profile, Step):
        return dataclasses.replace(profile, time=start)
    if isinstance(profile, Pulse):
        return dataclasses.replace(profile, start=start, stop=start + profile.stop - profile.start)
    if isinstance(profile, ExpTransient):
        return dataclasses.replace(profile, start=start)
    return None


def _short_loop(name: str, key: str) -> tuple[ClosedLoop, float, float]:
    sc = load_scenario(name)
    loop = sc.build_loop(key)
    moved = _shifted(loop.disturbance, DISTURBANCE_AT) if name in SHORT_HORIZON else None
    if moved is None:
        return loop, sc.horizon, sc.step
    loop.disturbance = moved
    return loop, SHORT_HORIZON[name], sc.step


#: A signal no larger than this throughout is round-off (d-hat and its rate in a run without
#: disturbance or model error, e.g. slfm_identification's, <= 2e-12): compared absolutely.
ROUND_OFF = 1e-9


def _scale(a: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    s = np.max(np.abs(a), axis=axis)
    return np.where(s > ROUND_OFF, s, 1.0) if axis is not None else (float(s) if s > ROUND_OFF else 1.0)


def assert_same_run(a: SimulationResult, g: SimulationResult, rtol: float = RTOL) -> None:
    """Affine result ``a`` equals generic result ``g``: grid and profiles exactly, states and
    signals to ``rtol`` of their scale, saturation indices and NaN patterns identically."""
    assert (a.mode, a.controller, a.n, a.diverged_at) == (g.mode, g.controller, g.n, g.diverged_at)
    for f in FIELDS_EXACT:
        np.testing.assert_array_equal(getattr(a, f), getattr(g, f), err_msg=f)
    for f in FIELDS_BY_COLUMN:
        A, G = getattr(a, f), getattr(g, f)
        assert A.shape == G.shape, f
        err = np.max(np.abs(A - G), axis=0, initial=0.0) / _scale(G, axis=0)
        assert np.all(err <= rtol), (f, err)
    for f in FIELDS_SCALED:
        A, G = getattr(a, f), getattr(g, f)
        assert A.shape == G.shape, f
        assert np.max(np.abs(A - G), initial=0.0) <= rtol * _scale(G), (f, np.max(np.abs(A - G)))
    np.testing.assert_array_equal(a.saturated, g.saturated)
    np.testing.assert_array_equal(np.isnan(a.sigma), np.isnan(g.sigma))
    np.testing.assert_array_equal(np.isnan(a.sigma_star), np.isnan(g.sigma_star))
    if not np.all(np.isnan(g.sigma)):
        s = _scale(g.sigma)
        assert np.max(np.abs(a.sigma - g.sigma)) <= rtol * s
        assert np.max(np.abs(a.sigma_star - g.sigma_star)) <= rtol * s


def _both(loop: ClosedLoop, horizon: float, dt: float) -> tuple[SimulationResult, SimulationResult]:
    return simulate(loop, horizon, dt, engine="affine"), simulate(loop, horizon, dt, engine="generic")


# --- RK4 algebra -------------------------------------------------------------------------


def _random_affine_loop(rng: np.random.Generator, N: int = 5) -> AffineLoop:
    M = rng.normal(size=(N, N)) - 2.0 * np.eye(N)
    z = np.zeros(N)
    law = AffineLaw(np.zeros(1), np.zeros(0), np.zeros(0), 0.0)
    return AffineLoop(1, N - 1, 0, M, rng.normal(size=N), rng.normal(size=N), z, None, 0.0, z, None, law)


def test_closed_form_step_and_stage_projections_equal_the_rk4_definition() -> None:
    """Phi_4 X + G [u; e] and the stage projections equal the RK4 stages written out."""
    rng = np.random.default_rng(3)
    sys = _random_affine_loop(rng)
    h = 0.05
    P = rng.normal(size=(2, sys.N))
    tab = rk4_tables(sys, h, list(P))
    X = rng.normal(size=sys.N)
    u, e = rng.normal(size=4), rng.normal(size=4)
    f = [sys.Bu * u[i] + sys.Bd * e[i] for i in range(4)]
    # The definition of classical RK4, stage by stage.
    stages = [X]
    k1 = sys.M @ X + f[0]
    stages.append(X + 0.5 * h * k1)
    k2 = sys.M @ stages[1] + f[1]
    stages.append(X + 0.5 * h * k2)
    k3 = sys.M @ stages[2] + f[2]
    stages.append(X + h * k3)
    k4 = sys.M @ stages[3] + f[3]
    X_next = X + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    np.testing.assert_allclose(tab.Phi @ X + tab.G @ np.concatenate([u, e]), X_next, rtol=1e-13, atol=1e-13)
    for row, rows, table in zip(P, tab.stage_rows, tab.forcing, strict=True):
        for i in range(4):
            projected = rows[i] @ X + sum(
                table[0, i - 1, j] * u[j] + table[1, i - 1, j] * e[j] for j in range(i)
            )
            assert projected == pytest.approx(row @ stages[i], rel=1e-13, abs=1e-13)


def test_phi4_and_g_are_the_closed_form_polynomials() -> None:
    """Phi_4 = sum_j (hM)^j / j!, j <= 4; G's blocks are h/6 E_i B with E_i of (R1)."""
    rng = np.random.default_rng(5)
    sys = _random_affine_loop(rng)
    h = 0.1
    tab = rk4_tables(sys, h, [])
    eye, hM = np.eye(sys.N), h * sys.M
    P2, P3 = hM @ hM, hM @ hM @ hM
    np.testing.assert_allclose(tab.Phi, eye + hM + P2 / 2 + P3 / 6 + P3 @ hM / 24, rtol=1e-13, atol=1e-14)
    E = [eye + hM + P2 / 2 + P3 / 4, 2 * eye + hM + P2 / 2, 2 * eye + hM, eye]
    expected = np.column_stack([h / 6 * Ei @ B for B in (sys.Bu, sys.Bd) for Ei in E])
    np.testing.assert_allclose(tab.G, expected, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("dt", [1e-3, 1.25e-4, 0.1, 1.0 / 3.0, 2e-5])
def test_sample_times_are_sample_time_exactly(dt: float) -> None:
    """The vectorised grid is bit-identical to sample_time(k, dt) of the nodes and simulate()."""
    steps = 3000
    np.testing.assert_array_equal(sample_times(steps, dt), [sample_time(k, dt) for k in range(steps + 1)])


# --- scalar pieces -------------------------------------------------------------------------

_SIGMAS = [0.0, -0.0, 1e-300, -1e-300, 1e-13, -1e-13, 0.004, -0.004, 0.01, -0.01, 0.0100001, -3.0, 2.5]
_SIGMAS += [np.inf, -np.inf, np.nan, *np.random.default_rng(0).normal(scale=0.02, size=200)]


@pytest.mark.parametrize("switching", ["sign", "sat"])
def test_scalar_reaching_term_is_bit_identical(switching: str) -> None:
    """The plain-float sign/sat equal LESOSMC.reaching_term (numpy) bit for bit, nan included."""
    p = plants.example1()
    ctrl = LESOSMC(p, output_surface(p, 20.0), 5.0, 4.5, switching, boundary_layer=0.01)
    fast = scalar_reaching_term(ctrl)
    assert fast is not ctrl.reaching_term
    for s in _SIGMAS:
        a, b = fast(float(s)), ctrl.reaching_term(float(s))
        assert (np.isnan(a) and np.isnan(b)) or (a == b and np.signbit(a) == np.signbit(b)), s


def _plant_with(function: str, gain: float = 1.5) -> plants.LinearPlant:
    internal = plants.InternalDisturbance(function, 1, gain)
    return plants.LinearPlant(np.eye(2), [[0], [1]], [[1], [0]], [[1, 0]], internal)


@pytest.mark.parametrize("function", sorted(set(plants.INTERNAL_TERMS) - {"none"}))
def test_scalar_internal_terms_equal_the_plants(function: str) -> None:
    """Every internal term's scalar form equals the plant's own d_int (to 1 ulp)."""
    p = _plant_with(function)
    d_int = scalar_internal_term(p)
    assert d_int is not None
    for v in np.linspace(-5.0, 5.0, 41):
        assert d_int(float(v)) == pytest.approx(p.internal(np.array([0.0, v])), rel=4e-16, abs=1e-300)


def test_internal_term_without_scalar_form_uses_the_plants(monkeypatch: pytest.MonkeyPatch) -> None:
    """A term the engine has no math version of is evaluated by the plant's own function."""
    monkeypatch.setitem(plants.INTERNAL_TERMS, "cube", lambda x, i: float(x[i] ** 3))
    assert "cube" not in SCALAR_INTERNAL_TERMS
    d_int = scalar_internal_term(_plant_with("cube", -2.0))
    assert d_int is not None
    assert d_int(1.5) == -2.0 * 1.5**3


def test_scalar_internal_term_overflow_is_inf_without_warning() -> None:
    """exp(x) beyond the float range gives +-inf and sin(inf) nan, as numpy does, but without
    a warning or an exception."""
    d_int = scalar_internal_term(plants.example1())
    negative = scalar_internal_term(_plant_with("exp", -2.0))
    sine = scalar_internal_term(_plant_with("sin"))
    assert d_int is not None and negative is not None and sine is not None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert d_int(1e3) == np.inf
        assert negative(1e3) == -np.inf
        assert np.isnan(d_int(np.nan))
        assert np.isnan(sine(np.inf))


# --- engine selection ----------------------------------------------------------------------


class _ProportionalOnly(Controller):
    """A controller with a law of its own and no affine_law()."""

    name = "P-only"

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        return -3.0 * float(est.x_hat[0]) - 2.0 * float(est.x_hat[1]), float("nan"), float("nan")


def _p_only_loop() -> ClosedLoop:
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    return ClosedLoop(p, obs, _ProportionalOnly(p), x0=[0.5, 0.0])


def test_affine_engine_refuses_a_controller_without_affine_law() -> None:
    """engine='affine' raises a ConfigurationError naming the engine and the controller."""
    loop = _p_only_loop()
    assert "no affine_law" in str(affine_engine_problem(loop))
    with pytest.raises(
        ConfigurationError, match=r"engine: 'affine' is not applicable: .*'P-only'.*affine_law"
    ):
        simulate(loop, 0.1, 1e-3, engine="affine")


def test_auto_engine_falls_back_to_the_generic_loop() -> None:
    """engine='auto' runs such a controller through the generic loop, bit for bit."""
    loop = _p_only_loop()
    a, g = simulate(loop, 0.5, 1e-3), simulate(loop, 0.5, 1e-3, engine="generic")
    for f in ("x", "z", "u", "y", "d_hat_rate"):
        np.testing.assert_array_equal(getattr(a, f), getattr(g, f))


def test_auto_engine_is_affine_for_every_shipped_controller() -> None:
    """Every shipped controller qualifies, and the default run is the affine one."""
    for name, key in CASES:
        assert affine_engine_problem(load_scenario(name).build_loop(key)) is None, (name, key)
    loop = load_scenario("slfm").build_loop("proposed")
    a, d = simulate(loop, 0.3, 1e-3, engine="affine"), simulate(loop, 0.3, 1e-3)
    np.testing.assert_array_equal(a.x, d.x)
    np.testing.assert_array_equal(a.u_unsaturated, d.u_unsaturated)


def test_instance_override_of_output_selects_the_generic_loop() -> None:
    """A wrapped controller.output (e.g. a call counter) is honoured: auto goes generic."""
    loop = load_scenario("example1").build_loop("gesobc")
    calls = []
    bound = loop.controller.output

    def counting(*args: object) -> object:
        calls.append(1)
        return bound(*args)  # type: ignore[arg-type]

    loop.controller.output = counting  # type: ignore[method-assign]
    assert "output" in str(affine_engine_problem(loop))
    simulate(loop, 0.01, 1e-3)
    assert len(calls) == 4 * 10 + 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"engine": "fast"}, "engine: unknown"),
        ({"engine": "affine", "mode": "sampled"}, "continuous mode only"),
    ],
)
def test_bad_engine_arguments(kwargs: dict[str, str], match: str) -> None:
    """An unknown engine, or 'affine' in sampled mode: one ConfigurationError naming it."""
    with pytest.raises(ConfigurationError, match=match):
        simulate(load_scenario("example1").build_loop("gesobc"), 0.1, 1e-3, **kwargs)  # type: ignore[arg-type]


def test_missing_disturbance_derivative_is_refused_by_both_engines() -> None:
    """The law's d-hat' read from the observer state needs k_d >= 1: same error both ways."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    ctrl = EGESOSMC(p, output_surface(p, 20.0), 5.0, 4.5, disturbance_derivative="observer_state")
    loop = ClosedLoop(p, obs, ctrl, x0=[1.0, 0.0])
    messages = []
    for engine in ("affine", "generic"):
        with pytest.raises(
            ConfigurationError, match=r"needs d-hat\^\(1\) but the observer has k_d = 0"
        ) as exc:
            simulate(loop, 0.1, 1e-3, engine=engine)
        messages.append(str(exc.value))
    assert messages[0] == messages[1]


# --- affine engine == generic engine -------------------------------------------------------


@pytest.mark.parametrize(("name", "key"), CASES)
def test_affine_engine_equals_generic_engine(name: str, key: str) -> None:
    """Every controller of every scenario: the same records to round-off (see the docstring).

    Short runs keep the start (Example 1's u in [-40, 30] saturates in the first 0.07 s) and
    move the scenario's own disturbance to t = 1 s (the SLFM pulse, Example 1's step,
    Example 2's transient).
    """
    loop, horizon, dt = _short_loop(name, key)
    a, g = _both(loop, horizon, dt)
    assert g.diverged_at is None
    assert len(g.t) == round(horizon / dt) + 1
    if name in SHORT_HORIZON:
        assert np.any(g.w != 0.0)  # the disturbance is in the run
    assert_same_run(a, g)


def test_example1_saturation_phase_is_compared() -> None:
    """The Example 1 runs above do contain saturated samples (for the controllers that hit the
    limits) and both engines saturate at exactly the same samples."""
    saturated = 0
    for key in load_scenario("example1").controllers:
        a, g = _both(*_short_loop("example1", key))
        np.testing.assert_array_equal(a.saturated, g.saturated)
        saturated += int(np.sum(g.saturated))
        if np.any(g.saturated):
            assert g.t[np.argmax(g.saturated)] < 0.1
    assert saturated > 100


def test_slfm_proposed_full_horizon() -> None:
    """The benchmark's run (SLFM, proposed, 14 s, pulse at 11-12 s), unchanged, both engines."""
    sc = load_scenario("slfm")
    a, g = _both(sc.build_loop("proposed"), sc.horizon, sc.step)
    assert np.any(g.w != 0.0)
    assert_same_run(a, g)


def test_slfm_lesosmc_with_sign_switching() -> None:
    """LESOSMC on the SLFM with ``sign`` (not the shipped ``sat``): sigma chatters through zero
    many times; the engines still agree (no round-off-level sign flip occurs)."""
    sc = load_scenario("slfm")
    spec = {**sc.controllers["lesosmc"], "switching": "sign"}
    observer, controller, x_hat0 = build_controller(sc.plant, sc.saturation, spec)
    base = sc.build_loop("lesosmc")
    loop = ClosedLoop(sc.plant, observer, controller, base.setpoint, base.disturbance, sc.x0, x_hat0)
    a, g = _both(loop, sc.horizon, sc.step)
    assert np.sum(np.diff(np.sign(g.sigma)) != 0) > 10
    np.testing.assert_array_equal(np.sign(a.sigma), np.sign(g.sigma))
    assert_same_run(a, g)


def test_proposed_on_a_linear_eso_reads_the_estimate_rate() -> None:
    """EGESOSMC on a k_d = 0 observer with the ``estimate_rate`` reading, D_1 = L[n] (y - C x-hat)."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    ctrl = EGESOSMC(p, output_surface(p, 20.0), 5.0, 4.5, disturbance_derivative="estimate_rate")
    loop = ClosedLoop(p, obs, ctrl, disturbance=Step(0.5, 3.0), x0=[1.0, 0.0], x_hat0="output")
    assert_same_run(*_both(loop, 1.5, 1e-3))


# --- divergence --------------------------------------------------------------------------


def _diverging_linear_loop() -> ClosedLoop:
    """Controller designed for Bu, true plant with -20 Bu: exponential growth."""
    p = plants.example1()
    linear = plants.LinearPlant(p.A, p.Bu, p.Bf, p.C)
    wrong = plants.LinearPlant(p.A, -20.0 * p.Bu, p.Bf, p.C)
    obs = ExtendedStateObserver(linear, 0, poles=[-5.0] * 3)
    return ClosedLoop(wrong, obs, GESOBC(linear, [-4.0, -4.0]), x0=[1.0, 0.0])


def test_divergence_stops_both_engines_at_the_same_sample() -> None:
    """Both stop with the same diverged_at and the same records before it, without warnings."""
    loop = _diverging_linear_loop()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a, g = _both(loop, 5.0, 1e-3)
    assert g.diverged_at is not None and 0.0 < g.diverged_at < 5.0
    assert a.diverged_at == g.diverged_at
    assert np.max(np.abs(g.x)) > 1e6
    assert_same_run(a, g)


def test_divergence_through_exp_overflow_is_silent_and_stops_where_generic_does() -> None:
    """d_int = exp(x1) overflows (x1 > 709) well before the 1e12 bound: the affine engine gets
    inf silently and stops at the same sample as the generic loop (which warns; silenced here)."""
    p = plants.example1()
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * 3)
    loop = ClosedLoop(p, obs, GESOBC(p, [-4.0, -4.0]), disturbance=Constant(1e3), x0=[1.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = simulate(loop, 2.0, 1e-3, engine="affine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = simulate(loop, 2.0, 1e-3, engine="generic")
    assert g.diverged_at is not None
    assert a.diverged_at == g.diverged_at
    assert len(a.t) == len(g.t)
    assert np.all(np.isfinite(a.x)) and np.all(np.isfinite(a.u))
    assert_same_run(a, g)


def test_divergence_in_a_later_check_block_and_at_the_start() -> None:
    """Divergence after several check blocks is found at its sample; X(0) beyond the bound
    gives an empty record with diverged_at = 0, as in the generic loop."""
    loop = _diverging_linear_loop()
    loop.observer = ExtendedStateObserver(loop.controller.plant, 0, poles=[-5.0] * 3)
    loop.x0 = np.array([1e-9, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a, g = _both(loop, 8.0, 1e-3)
    assert g.diverged_at is not None and g.diverged_at > 1.0  # > two 512-step blocks
    assert_same_run(a, g)
    loop.x0 = np.array([2e12, 0.0])
    a, g = _both(loop, 0.1, 1e-3)
    assert a.diverged_at == g.diverged_at == 0.0
    assert len(a.t) == len(g.t) == 0
