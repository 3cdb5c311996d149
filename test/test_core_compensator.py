"""EGESOBC disturbance compensator u_g (eq. 5-6) synthesised by polynomial division.

Truth used here
---------------
* Hand algebra. Example 1, Kx = [-4, -4]: N_u = 1, N_f = s + 5 (C adj(sI - A-bar) Bf = s - a22),
  so u_g = -5 d-hat - d-hat' with no zeta. Example 2, Kx = [-9, -18, -31.5]:
  N_u = s + 3, N_f = 0.75 s^2 + 11.25 s + 25 = (s + 3)(0.75 s + 9) - 2, so the quotient is
  [9, 0.75], phi = -3 and the remainder -2/(s + 3) has residue H Gamma = -2.
* A second method for the whole compensator: its transfer function -Q(s) - H (sI - phi)^-1 Gamma
  must equal -N_f(s)/N_u(s) = -[C (sI - A-bar)^-1 Bf] / [C (sI - A-bar)^-1 Bu], which is
  evaluated here at test frequencies by solving (sI - A-bar) v = B directly.
* For the SLFM's imaginary-axis zeros: damping the compensator's poles must keep the DC gain
  (s = 0) and put every pole in the open left half plane.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.compensator import compensator_zoh, synthesize_compensator
from egeso_smc_ros.core.controllers import equivalent_state_feedback
from egeso_smc_ros.core.errors import ConfigurationError, DesignError
from egeso_smc_ros.core.placement import state_feedback_gain
from egeso_smc_ros.core.surface import explicit_surface

TEST_FREQUENCIES = (0.0, 0.3 + 1.0j, 2.0j, -1.0 + 0.5j, 5.0, 7.0 - 3.0j)
SLFM_C = [5.0, -24.3847, 1.0, -0.2]


def _required(plant: plants.LinearPlant, Kx: np.ndarray, s: complex) -> complex:
    """-N_f(s)/N_u(s) from the closed-loop transfer functions, by direct linear solves."""
    Abar = plant.A + plant.Bu @ np.reshape(Kx, (1, -1))
    M = s * np.eye(plant.n) - Abar
    gu = (plant.C @ np.linalg.solve(M, plant.Bu.astype(complex))).item()
    gf = (plant.C @ np.linalg.solve(M, plant.Bf.astype(complex))).item()
    return -gf / gu


def _realised(comp: object, s: complex) -> complex:
    """Transfer function of u_g from d-hat: -sum q_j s^j - H (sI - phi)^-1 Gamma."""
    q = comp.quotient  # type: ignore[attr-defined]
    val = -sum(qj * s**j for j, qj in enumerate(q))
    if comp.order:  # type: ignore[attr-defined]
        p = comp.order  # type: ignore[attr-defined]
        val -= (comp.H @ np.linalg.solve(s * np.eye(p) - comp.phi, comp.Gamma.astype(complex))).item()  # type: ignore[attr-defined]
    return complex(val)


def _slfm_kx() -> np.ndarray:
    p = plants.slfm()
    return equivalent_state_feedback(p, explicit_surface(p, SLFM_C, 1.0), 30.0)


def test_example1_compensator_closed_form() -> None:
    """u_g = -5 d-hat - d-hat': quotient [5, 1], no zeta."""
    comp = synthesize_compensator(plants.example1(), [-4.0, -4.0])
    np.testing.assert_allclose(comp.quotient, [5.0, 1.0], rtol=1e-12)
    assert comp.order == 0
    assert comp.derivative_order == 1


def test_example2_compensator_closed_form() -> None:
    """Quotient [9, 0.75], phi = -3 (the minimum-phase zero), residue H Gamma = -2."""
    p = plants.example2()
    Kx = state_feedback_gain(p.A, p.Bu, [-5.0, -5.0, -5.0])
    comp = synthesize_compensator(p, Kx)
    np.testing.assert_allclose(comp.quotient, [9.0, 0.75], rtol=1e-9)
    assert comp.order == 1
    np.testing.assert_allclose(comp.phi, [[-3.0]], rtol=1e-9)
    assert (comp.H @ comp.Gamma).item() == pytest.approx(-2.0, rel=1e-9)


@pytest.mark.parametrize(
    ("name", "poles"),
    [
        ("example1", [-2.0, -3.0]),
        ("example1", [-1.0 + 2.0j, -1.0 - 2.0j]),
        ("example2", [-5.0, -5.0, -5.0]),
        ("example2", [-2.0, -4.0, -6.0]),
        ("example2", [-1.0, -3.0 + 1.0j, -3.0 - 1.0j]),
    ],
)
@pytest.mark.parametrize("s", TEST_FREQUENCIES)
def test_compensator_transfer_function_equals_minus_nf_over_nu(
    name: str, poles: list[complex], s: complex
) -> None:
    """-Q(s) - H (sI - phi)^-1 Gamma = -N_f(s)/N_u(s), the perfect-rejection requirement."""
    p = plants.preset(name)
    Kx = state_feedback_gain(p.A, p.Bu, poles)[0]
    comp = synthesize_compensator(p, Kx)
    assert _realised(comp, s) == pytest.approx(_required(p, Kx, s), rel=1e-8, abs=1e-10)


@pytest.mark.parametrize("s", [0.0, 0.3 + 1.0j, 5.0, 7.0 - 3.0j, 50.0j])
def test_slfm_exact_remainder_matches_but_warns(s: complex) -> None:
    """SLFM: the exact remainder realises -N_f/N_u, with a warning about its undamped poles."""
    p = plants.slfm()
    Kx = _slfm_kx()
    with pytest.warns(UserWarning, match="imaginary-axis zeros"):
        comp = synthesize_compensator(p, Kx, "exact")
    eig = np.linalg.eigvals(comp.phi)
    np.testing.assert_allclose(np.abs(eig.real), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(eig.imag)), [np.sqrt(436.21)] * 2, rtol=1e-9)
    assert _realised(comp, s) == pytest.approx(_required(p, Kx, s), rel=1e-8, abs=1e-10)


def test_slfm_damped_remainder_keeps_dc_gain_and_is_stable() -> None:
    """Damped: poles moved to s^2 + 2 (0.7) w s + w^2 (w = 20.89), same DC gain, no warning."""
    p = plants.slfm()
    Kx = _slfm_kx()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        comp = synthesize_compensator(p, Kx, "damped", damping=0.7)
    eig = np.linalg.eigvals(comp.phi)
    assert np.all(eig.real < 0)
    w = np.sqrt(436.21)
    np.testing.assert_allclose(np.sort(eig.real), [-0.7 * w] * 2, rtol=1e-9)
    np.testing.assert_allclose(np.abs(eig), [w, w], rtol=1e-9)
    assert _realised(comp, 0.0) == pytest.approx(_required(p, Kx, 0.0), rel=1e-9)
    # Away from s = 0 the damped realisation is a different filter.
    assert _realised(comp, 20.0j) != pytest.approx(_required(p, Kx, 20.0j), rel=1e-3)


@pytest.mark.parametrize("name", ["example2", "slfm"])
def test_drop_remainder_has_no_zeta_and_keeps_the_quotient(name: str) -> None:
    """Drop: only the polynomial part remains (same quotient as the exact synthesis)."""
    p = plants.preset(name)
    Kx = _slfm_kx() if name == "slfm" else state_feedback_gain(p.A, p.Bu, [-5.0] * 3)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exact = synthesize_compensator(p, Kx, "exact")
    drop = synthesize_compensator(p, Kx, "drop")
    assert exact.order > 0
    assert drop.order == 0
    np.testing.assert_allclose(drop.quotient, exact.quotient)


def test_damped_equals_exact_without_imaginary_axis_zeros() -> None:
    """Example 2 has no imaginary-axis zero: damped changes nothing."""
    p = plants.example2()
    Kx = state_feedback_gain(p.A, p.Bu, [-5.0] * 3)[0]
    a, b = synthesize_compensator(p, Kx, "exact"), synthesize_compensator(p, Kx, "damped")
    for attr in ("quotient", "phi", "Gamma", "H"):
        np.testing.assert_allclose(getattr(a, attr), getattr(b, attr))


def test_non_minimum_phase_input_zero_is_a_design_error() -> None:
    """N_u = s - 1 (C = [-1, 1]) makes R/N_u unstable: refused, pointing to remainder: drop."""
    plant = plants.LinearPlant([[0.0, 1.0], [-2.0, -3.0]], [[0.0], [1.0]], [[1.0], [0.0]], [[-1.0, 1.0]])
    with pytest.raises(DesignError, match="non-minimum-phase"):
        synthesize_compensator(plant, [0.0, 0.0])
    assert synthesize_compensator(plant, [0.0, 0.0], "drop").order == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"remainder": "approx"}, r"compensator\.remainder"), ({"damping": 0.0}, r"compensator\.damping")],
)
def test_bad_compensator_options(kwargs: dict[str, object], match: str) -> None:
    """Unknown remainder mode or a damping ratio outside (0, 1] names the field."""
    with pytest.raises(ConfigurationError, match=match):
        synthesize_compensator(plants.example1(), [-4.0, -4.0], **kwargs)  # type: ignore[arg-type]


def test_compensator_zoh_matches_closed_form_first_order() -> None:
    """zeta' = -3 zeta + d: Phi = e^{-3 dt}, Gamma_d = (1 - e^{-3 dt})/3 (exact for d held)."""
    p = plants.example2()
    comp = synthesize_compensator(p, state_feedback_gain(p.A, p.Bu, [-5.0] * 3)[0])
    dt = 0.01
    Phi, Gd = compensator_zoh(comp, dt)
    np.testing.assert_allclose(Phi, [[np.exp(-3 * dt)]], rtol=1e-12)
    np.testing.assert_allclose(Gd, [(1 - np.exp(-3 * dt)) / 3], rtol=1e-12)
