"""Invariant zeros and the disturbance-derivative order k_d (Sec. 3.1, eq. 8).

Truth used here
---------------
* Closed forms derived by hand from the plant equations (eq. 31-32, 36, 42), i.e. the
  numerator of C (sI - A)^-1 B:

  - Example 1: C adj(sI - A) Bu = 1 (no zero), C adj(sI - A) Bf = s + 1 (zero -1).
  - Example 2: C (sI - A)^-1 Bu = (s + 3) / (s - 1)^3 and
    C (sI - A)^-1 Bf = (0.75 s^2 - 2.25 s + 2.5) / (s - 1)^3, zeros 1.5 +- j sqrt(13/12).
  - SLFM: eliminating alpha from eq. 42 gives the u-numerator b (s^2 + 1372.6 - 936.39) and
    the d-numerator s^2 + 1372.6.

* A second method: the roots of the numerator returned by :func:`scipy.signal.ss2tf`.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.signal

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.compensator import numerator
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.zeros import classify_zeros, disturbance_order, invariant_zeros

SLFM_B = 72.4593

#: (preset, channel) -> zeros derived by hand.
CLOSED_FORM_ZEROS = {
    ("example1", "Bu"): np.array([], dtype=complex),
    ("example1", "Bf"): np.array([-1.0 + 0j]),
    ("example2", "Bu"): np.array([-3.0 + 0j]),
    ("example2", "Bf"): 1.5 + np.array([-1j, 1j]) * np.sqrt(13.0 / 12.0),
    ("slfm", "Bu"): np.array([-1j, 1j]) * np.sqrt(1372.6 - 936.39),
    ("slfm", "Bf"): np.array([-1j, 1j]) * np.sqrt(1372.6),
}

#: (preset, channel) -> numerator polynomial (descending powers) for the monic det(sI - A).
CLOSED_FORM_NUMERATORS = {
    ("example1", "Bu"): [1.0],
    ("example1", "Bf"): [1.0, 1.0],
    ("example2", "Bu"): [1.0, 3.0],
    ("example2", "Bf"): [0.75, -2.25, 2.5],
    ("slfm", "Bu"): [SLFM_B, 0.0, SLFM_B * (1372.6 - 936.39)],
    ("slfm", "Bf"): [1.0, 0.0, 1372.6],
}


def _sorted(z: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.asarray(z, dtype=complex))


def _ss2tf_zeros(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Roots of the ss2tf numerator, leading round-off coefficients removed."""
    num = scipy.signal.ss2tf(A, B, C, np.zeros((1, 1)))[0][0]
    tol = 1e-9 * np.max(np.abs(num))
    first = int(np.argmax(np.abs(num) > tol))
    return np.roots(num[first:])


@pytest.mark.parametrize(("name", "channel"), sorted(CLOSED_FORM_ZEROS))
def test_invariant_zeros_match_closed_form(name: str, channel: str) -> None:
    """Pencil zeros equal the hand-derived zeros of the numerator of C (sI - A)^-1 B."""
    p = plants.preset(name)
    z = invariant_zeros(p.A, getattr(p, channel), p.C)
    expected = CLOSED_FORM_ZEROS[(name, channel)]
    assert len(z) == len(expected)
    np.testing.assert_allclose(
        _sorted(z), _sorted(expected), atol=1e-7 * max(1.0, np.max(np.abs(expected), initial=1))
    )


@pytest.mark.parametrize(("name", "channel"), sorted(CLOSED_FORM_ZEROS))
def test_invariant_zeros_match_ss2tf_numerator_roots(name: str, channel: str) -> None:
    """Second method: the roots of scipy's transfer-function numerator."""
    p = plants.preset(name)
    B = getattr(p, channel)
    z = invariant_zeros(p.A, B, p.C)
    z2 = _ss2tf_zeros(p.A, B, p.C)
    assert len(z) == len(z2)
    np.testing.assert_allclose(_sorted(z), _sorted(z2), atol=1e-6 * max(1.0, np.max(np.abs(z2), initial=1)))


@pytest.mark.parametrize(("name", "channel"), sorted(CLOSED_FORM_NUMERATORS))
def test_numerator_polynomial_matches_closed_form(name: str, channel: str) -> None:
    """N(s) (zeros and high-frequency gain) equals the hand-derived numerator."""
    p = plants.preset(name)
    N = numerator(p.A, getattr(p, channel), p.C)
    expected = np.array(CLOSED_FORM_NUMERATORS[(name, channel)])
    np.testing.assert_allclose(N, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))


def test_zeros_are_invariant_under_state_feedback_on_bu() -> None:
    """Zeros of (A + Bu K, Bu, C) equal those of (A, Bu, C) for any K (SISO invariance)."""
    p = plants.example2()
    rng = np.random.default_rng(1)
    for _ in range(3):
        K = rng.normal(size=(1, 3)) * 5
        z = invariant_zeros(p.A + p.Bu @ K, p.Bu, p.C)
        np.testing.assert_allclose(_sorted(z), [-3.0], atol=1e-8)


def test_classify_zeros_by_sign_of_real_part() -> None:
    """Left half plane -> minimum phase, right -> non-minimum phase, Re = 0 -> imaginary axis."""
    c = classify_zeros(np.array([-1.0, 2.0, 3j, -3j, 0.0, -0.5 + 1j, -0.5 - 1j]))
    np.testing.assert_allclose(_sorted(c.minimum_phase), _sorted([-1.0, -0.5 + 1j, -0.5 - 1j]))
    np.testing.assert_allclose(c.non_minimum_phase, [2.0])
    np.testing.assert_allclose(_sorted(c.imaginary_axis), _sorted([3j, -3j, 0.0]))
    assert c.total == 7


@pytest.mark.parametrize(
    ("name", "mp_u", "nmp_u", "axis_u", "mp_f", "nmp_f", "axis_f"),
    [
        ("example1", 0, 0, 0, 1, 0, 0),
        ("example2", 1, 0, 0, 0, 2, 0),
        ("slfm", 0, 0, 2, 0, 0, 2),
    ],
)
def test_classification_of_plant_zeros(
    name: str, mp_u: int, nmp_u: int, axis_u: int, mp_f: int, nmp_f: int, axis_f: int
) -> None:
    """The classification follows from the closed-form zeros above."""
    p = plants.preset(name)
    cu = classify_zeros(invariant_zeros(p.A, p.Bu, p.C))
    cf = classify_zeros(invariant_zeros(p.A, p.Bf, p.C))
    assert (len(cu.minimum_phase), len(cu.non_minimum_phase), len(cu.imaginary_axis)) == (mp_u, nmp_u, axis_u)
    assert (len(cf.minimum_phase), len(cf.non_minimum_phase), len(cf.imaginary_axis)) == (mp_f, nmp_f, axis_f)


@pytest.mark.parametrize(("name", "k_d"), [("example1", 1), ("example2", 1)])
def test_disturbance_order_eq8_without_warning(name: str, k_d: int) -> None:
    """k_d = max(0, m_f - m_u): example 1: 1 - 0 = 1; example 2: 2 - 1 = 1; Assumption 2 holds."""
    p = plants.preset(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        order = disturbance_order(p.A, p.Bu, p.Bf, p.C)
    assert order.k_d == k_d
    assert order.assumption2_holds


def test_disturbance_order_slfm_warns_about_assumption2() -> None:
    """SLFM: m_f = m_u = 2 gives k_d = 0, and the zeros +-20.89j violate Assumption 2."""
    p = plants.slfm()
    with pytest.warns(UserWarning, match="Assumption 2"):
        order = disturbance_order(p.A, p.Bu, p.Bf, p.C)
    assert order.k_d == 0
    assert not order.assumption2_holds


def test_disturbance_order_explicit_override() -> None:
    """An explicit k_d wins over eq. 8 (the paper's SLFM observer has k_d = 1)."""
    p = plants.slfm()
    with pytest.warns(UserWarning, match="Assumption 2"):
        order = disturbance_order(p.A, p.Bu, p.Bf, p.C, override=1)
    assert order.k_d == 1
    p1 = plants.example1()
    assert disturbance_order(p1.A, p1.Bu, p1.Bf, p1.C, override=3).k_d == 3
    assert disturbance_order(p1.A, p1.Bu, p1.Bf, p1.C, override=0).k_d == 0


@pytest.mark.parametrize("bad", [-1, 1.5, True, "two"])
def test_disturbance_order_rejects_bad_override(bad: object) -> None:
    """A negative, fractional, boolean or textual k_d is refused, naming observer.k_d."""
    p = plants.example1()
    with pytest.raises(ConfigurationError, match=r"observer\.k_d"):
        disturbance_order(p.A, p.Bu, p.Bf, p.C, override=bad)  # type: ignore[arg-type]
