"""Identification of eq. 42 from a recorded run, in the core (no ROS; the ROS route is
test_ros_identification.py).

Truth used here
---------------
* The "unit" is the eq. 40-41 plant of the data sheet's constants with Km +15 % and Ks -10 %
  (``slfm_from_constants`` of the changed constants: an independent route to the true a32, a33,
  a42, b3). Its runs are the core's sampled closed loop of the identification scenario's
  controller, designed on the data sheet's plant, with theta quantised as a 4096-count encoder
  reads it and white noise on alpha: what a bag of the arm holds.
* The sampled model is checked against ``scipy.signal.dlsim`` on ``cont2discrete(zoh)``.
* Identifiability from theta alone: the transfer function theta/u of eq. 42 has four free
  coefficients, and the map (a32, a33, a42, b3) -> coefficients, from ``scipy.signal.ss2tf``,
  is locally one-to-one (full-rank Jacobian), so theta alone fixes all four (the reason tested).
* The eq. 40-41 combinations: the plant of known constants gives them back.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from egeso_smc_ros.core.identification import (
    IdentificationError,
    Record,
    free_entries_structure,
    identify,
    nrmse_fit,
    response,
    slfm_constants,
    slfm_structure,
    validation_fit,
)
from egeso_smc_ros.core.plant import QuanserFlexLinkConstants, slfm_from_constants
from egeso_smc_ros.core.profiles import profile_from_dict
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.sensor import Sensor
from egeso_smc_ros.core.simulation import simulate

SHEET = QuanserFlexLinkConstants()
UNIT = replace(SHEET, Km=1.15 * SHEET.Km, Ks=0.9 * SHEET.Ks)
CHIRP = {"type": "chirp", "amplitude": 0.15, "start_frequency": 0.2, "end_frequency": 8.0, "duration": 20.0}
NAMES = ("a32", "a33", "a42", "b3")


def truth(plant: object) -> dict[str, float]:
    A, Bu = plant.A, plant.Bu
    return {"a32": A[2, 1], "a33": A[2, 2], "a42": A[3, 1], "b3": Bu[2, 0]}


def run(constants: QuanserFlexLinkConstants, setpoint: object = None, horizon: float = 30.0) -> object:
    """The identification scenario's loop on the plant of ``constants``, sampled, the encoder
    in the loop (the observer sees the counts)."""
    sc = load_scenario("slfm_identification")
    loop = replace(sc.build_loop("identification"), plant=slfm_from_constants(constants))
    if setpoint is not None:
        loop = replace(loop, setpoint=profile_from_dict(setpoint))
    return simulate(loop, horizon, sc.step, "sampled", sensor=Sensor(counts_per_rev=4096))


def record(res: object, alpha: bool = True, seed: int = 0) -> Record:
    """What a bag holds: the encoder's theta, alpha with noise (0.5 mrad), the voltage held."""
    enc = Sensor(counts_per_rev=4096)
    theta = np.array([enc.quantize(v) for v in res.x[:, 0]])
    columns, names = [theta], ["theta"]
    if alpha:
        noise = np.random.default_rng(seed).normal(0.0, 5e-4, len(res.t))
        columns.append(res.x[:, 1] + noise)
        names.append("alpha")
    return Record(0.001, res.u, np.column_stack(columns), np.eye(4)[: len(names)], tuple(names))


@pytest.fixture(scope="module")
def prbs_run() -> object:
    return run(UNIT)


@pytest.fixture(scope="module")
def chirp_run() -> object:
    return run(UNIT, CHIRP, 21.0)


# ---------------------------------------------------------------- the experiment is safe
CORNERS = [(0.8, 0.8), (0.8, 1.2), (1.2, 0.8), (1.2, 1.2)]


@pytest.mark.parametrize(
    ("ks", "km"), [(1.0, 1.0), *(pytest.param(*c, marks=pytest.mark.slow) for c in CORNERS)]
)
def test_identification_run_stays_inside_its_stated_bounds(ks: float, km: float) -> None:
    """The scenario's claim: on the data sheet's plant and with Ks, Km each +-20 %, the PRBS and
    the validation chirp keep |u| <= 2 V (inside +-10 V, never saturated), |alpha| <= 0.1 rad."""
    constants = replace(SHEET, Ks=ks * SHEET.Ks, Km=km * SHEET.Km)
    for res in (run(constants), run(constants, CHIRP, 21.0)):
        assert res.diverged_at is None
        assert np.max(np.abs(res.u)) <= 2.0
        assert np.max(np.abs(res.x[:, 1])) <= 0.1
        assert np.max(np.abs(res.x[:, 0])) <= 0.25


# ---------------------------------------------------------------- the sampled model
def test_response_equals_scipy_dlsim_on_the_zoh_model() -> None:
    plant = slfm_from_constants(UNIT)
    u = np.random.default_rng(1).normal(0.0, 1.0, 3000)
    x0 = np.array([0.1, -0.02, 0.3, 0.0])
    resp = response(plant.A, plant.Bu, 0.001, u, np.eye(4)[:2])
    sysd = signal.cont2discrete((plant.A, plant.Bu, np.eye(4)[:2], np.zeros((2, 1))), 0.001, "zoh")
    _, y, _ = signal.dlsim(sysd, u, x0=x0)
    np.testing.assert_allclose(resp.outputs(x0), y, rtol=0, atol=1e-9 * np.max(np.abs(y)))


def test_nrmse_fit() -> None:
    y = np.sin(np.linspace(0, 10, 500))
    assert nrmse_fit(y, y) == 100.0
    assert nrmse_fit(y, np.full_like(y, y.mean())) == pytest.approx(0.0)
    assert nrmse_fit(y, 0.9 * y + 0.1 * y.mean()) == pytest.approx(90.0)


# ---------------------------------------------------------------- recovery
@pytest.mark.parametrize("alpha", [True, False], ids=["theta_alpha", "theta_only"])
def test_recovers_the_units_eq_42_within_2_percent_and_its_errors_cover_the_truth(
    prbs_run: object, chirp_run: object, alpha: bool
) -> None:
    true = truth(slfm_from_constants(UNIT))
    fit = identify(slfm_structure(slfm_from_constants(SHEET)), record(prbs_run, alpha))
    for name, value, se in zip(fit.structure.names, fit.estimates, fit.standard_errors, strict=True):
        assert abs(value / true[name] - 1) < 0.02, name
        assert abs(value - true[name]) <= 3.0 * se, (name, value, true[name], se)
        assert se < 0.01 * abs(value)
    assert fit.holdout_fit["theta"] >= 95.0
    assert validation_fit(fit, record(chirp_run, alpha, seed=1))["theta"] >= 95.0


@pytest.mark.slow
def test_standard_errors_are_calibrated_over_noise_realisations(prbs_run: object) -> None:
    """Six realisations of the alpha noise: the errors over their standard errors, z, have an RMS
    near 1 (measured 1.08 here): the standard errors are neither optimistic nor vacuous."""
    true = truth(slfm_from_constants(UNIT))
    structure = slfm_structure(slfm_from_constants(SHEET))
    z = []
    for seed in range(6):
        fit = identify(structure, record(prbs_run, True, seed))
        z += [(v - true[n]) / s for n, v, s in zip(NAMES, fit.estimates, fit.standard_errors, strict=True)]
    assert 0.5 <= float(np.sqrt(np.mean(np.square(z)))) <= 2.0


def test_theta_alone_identifies_eq_42_because_its_transfer_function_fixes_all_four() -> None:
    """theta/u of eq. 42 = b3 (s^2 - a42 - a32) / (s (s^3 - a33 s^2 - a42 s + a33 (a32 + a42))):
    five coefficients (b3, -b3 (a32 + a42); -a33, -a42, a33 (a32 + a42)), whose Jacobian in
    (a32, a33, a42, b3) has rank 4 (finite differences of scipy's ss2tf): no direction of the
    four leaves theta unchanged, so theta alone identifies them (alpha sharpens the errors)."""
    structure = slfm_structure(slfm_from_constants(SHEET))
    p = structure.initial()

    def coefficients(q: np.ndarray) -> np.ndarray:
        A, Bu = structure.matrices(q)
        num, den = signal.ss2tf(A, Bu, np.eye(4)[:1], np.zeros((1, 1)))
        return np.concatenate([num[0][[2, 4]], den[1:4]])  # b3, -b3 (a32 + a42); -a33, -a42, ...

    J = np.column_stack(
        [
            (coefficients(p + h) - coefficients(p - h)) / (2 * h[i])
            for i, h in enumerate(np.diag(1e-6 * np.abs(p)))
        ]
    )
    J = J / np.abs(coefficients(p))[:, None] * np.abs(p)[None, :]  # relative sensitivities
    singular = np.linalg.svd(J, compute_uv=False)
    assert np.linalg.matrix_rank(J) == 4 and singular[-1] / singular[0] > 1e-4
    # The transfer function is the one in the docstring (its zeros carry a32 + a42).
    num = signal.ss2tf(*structure.matrices(p), np.eye(4)[:1], np.zeros((1, 1)))[0][0]
    assert num[4] == pytest.approx(-p[3] * (p[2] + p[0]), rel=1e-9)


def test_state_space_model_fits_the_entries_marked_free(prbs_run: object) -> None:
    """The base plant is the unit's except A[2,1] (+10 %) and Bu[2] (-10 %): marked free, those
    two come back within 2 %, the others kept as given."""
    true = slfm_from_constants(UNIT)
    A, Bu = true.A.copy(), true.Bu.copy()
    A[2, 1] *= 1.1
    Bu[2, 0] *= 0.9
    structure = free_entries_structure(replace(true, A=A, Bu=Bu), ["A[2,1]", "Bu[2]"])
    fit = identify(structure, record(prbs_run, alpha=False))
    assert fit.structure.names == ("A[2,1]", "Bu[2]")
    np.testing.assert_allclose(fit.estimates, [true.A[2, 1], true.Bu[2, 0]], rtol=0.02)
    np.testing.assert_array_equal(fit.plant.A[3], A[3])
    with pytest.raises(Exception, match="only entries of A and Bu"):
        free_entries_structure(true, ["Bf[2]"])


# ---------------------------------------------------------------- refusals
def test_a_bad_record_is_refused_in_one_line_naming_what_is_missing(prbs_run: object) -> None:
    rec = record(prbs_run)
    structure = slfm_structure(slfm_from_constants(SHEET))
    cases = {
        "no voltage": replace(rec, u=np.full_like(rec.u, np.nan)),
        "run too short": replace(rec, u=rec.u[:1500], y=rec.y[:1500]),
        "excitation too weak: the voltage is constant": replace(rec, u=np.full_like(rec.u, 0.3)),
    }
    for expected, bad in cases.items():
        with pytest.raises(IdentificationError, match=expected) as info:
            identify(structure, bad)
        assert "\n" not in str(info.value)
    with pytest.raises(IdentificationError, match="did not converge"):
        identify(structure, rec, max_nfev=1)


def test_a_slow_excitation_leaves_the_flexible_mode_unidentified() -> None:
    """A 0.1-0.5 Hz chirp moves theta but hardly bends the link: the flexible mode's entries get
    standard errors beyond the 5 % limit, said with the parameter's name."""
    slow = {"type": "chirp", "amplitude": 0.15, "start_frequency": 0.1, "end_frequency": 0.5, "duration": 20}
    res = run(UNIT, slow, 20.0)
    with pytest.raises(IdentificationError, match=r"excitation too weak to identify (a32|a42|b3|a33)"):
        identify(slfm_structure(slfm_from_constants(SHEET)), record(res, alpha=False))


# ---------------------------------------------------------------- eq. 40-41
def test_constants_fixed_by_eq_42_given_jeq() -> None:
    plant = slfm_from_constants(UNIT)
    est = truth(plant)
    got = slfm_constants(est, np.zeros((4, 4)), SHEET)
    assert got["Ks"][0] == pytest.approx(UNIT.Ks, rel=1e-12)
    assert got["Jl"][0] == pytest.approx(UNIT.Jl, rel=1e-12)
    assert got["Km"][0] == pytest.approx(UNIT.Km, rel=1e-12)
    tpv = UNIT.eta_g * UNIT.Kg * UNIT.eta_m * UNIT.Kt / UNIT.Rm
    assert got["torque_per_volt"][0] == pytest.approx(tpv, rel=1e-12)
    # Standard errors by the delta method: Ks = a32 Jeq has se(a32) Jeq.
    cov = np.diag([4.0, 0.0, 0.0, 0.0])
    assert slfm_constants(est, cov, SHEET)["Ks"][1] == pytest.approx(2.0 * SHEET.Jeq, rel=1e-6)
