"""Pole placement (Ackermann) for controllers and observers, repeated poles included.

Truth used here
---------------
* The characteristic polynomial of the closed-loop matrix must equal prod (s - p_i):
  ``np.poly(A + B K)`` against ``np.poly(poles)``. This is the well-conditioned comparison for
  repeated poles, whose computed eigenvalues scatter by ~eps^(1/m).
* For distinct poles, the eigenvalues themselves, and a second method: the single-input gain is
  unique, so :func:`scipy.signal.place_poles` must return the same gain.
* Hand derivation for Example 2: with Bu = [2, 0, 0]^T the characteristic polynomial of
  A + Bu Kx is s^3 - (3 + 2 k1) s^2 - 2 (-1.5 + 2 k2) s - 2 (0.5 + 2 k3); matching (s + 5)^3
  gives Kx = [-9, -18, -31.5].
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.errors import ConfigurationError, DesignError
from egeso_smc_ros.core.observer import ExtendedStateObserver, extended_matrices
from egeso_smc_ros.core.placement import is_hurwitz, observer_gain, place_siso, state_feedback_gain


def _assert_char_poly(M: np.ndarray, poles: list[complex], rtol: float = 1e-9) -> None:
    got = np.poly(M)
    want = np.real(np.poly(poles))
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.max(np.abs(want)))


def test_example2_state_feedback_matches_hand_derivation() -> None:
    """All three poles at -5 give Kx = [-9, -18, -31.5] (derived by coefficient matching)."""
    p = plants.example2()
    Kx = state_feedback_gain(p.A, p.Bu, [-5.0, -5.0, -5.0])
    np.testing.assert_allclose(Kx, [[-9.0, -18.0, -31.5]], rtol=1e-12)
    _assert_char_poly(p.A + p.Bu @ Kx, [-5.0] * 3)


def test_example1_state_feedback_poles_minus2_minus3() -> None:
    """Example 1: poles -2, -3 give Kx = [-4, -4] (A-bar = [[0, 1], [-6, -5]])."""
    p = plants.example1()
    Kx = state_feedback_gain(p.A, p.Bu, [-2.0, -3.0])
    np.testing.assert_allclose(Kx, [[-4.0, -4.0]], rtol=1e-12)


@pytest.mark.parametrize("name", ["example1", "example2", "slfm"])
def test_repeated_observer_poles_all_at_minus5(name: str) -> None:
    """The EGESO (k_d = 1) with every pole at -5: 4, 5 and 6 states; compare char. polynomials."""
    p = plants.preset(name)
    obs = ExtendedStateObserver(p, 1, poles=[-5.0] * (p.n + 2))
    assert obs.n == p.n + 2
    _assert_char_poly(obs.F, [-5.0] * obs.n, rtol=1e-7)


def test_example1_egeso_four_states_at_minus5_coefficients() -> None:
    """(s + 5)^4 = s^4 + 20 s^3 + 150 s^2 + 500 s + 625, written out."""
    obs = ExtendedStateObserver(plants.example1(), 1, poles=-5.0 * np.ones(4))
    np.testing.assert_allclose(np.poly(obs.F), [1.0, 20.0, 150.0, 500.0, 625.0], rtol=1e-10)


@pytest.mark.parametrize(
    ("name", "poles"),
    [
        ("example1", [-2.0, -7.0]),
        ("example2", [-1.0, -2.0 + 3.0j, -2.0 - 3.0j]),
        ("slfm", [-30.0, -7.8, -8.4 + 12.8j, -8.4 - 12.8j]),
    ],
)
def test_distinct_state_feedback_poles_eigenvalues_and_scipy(name: str, poles: list[complex]) -> None:
    """Distinct poles: eig(A + Bu Kx) = poles, and Kx = -scipy place_poles gain (unique for SISO)."""
    p = plants.preset(name)
    Kx = state_feedback_gain(p.A, p.Bu, poles)
    eig = np.linalg.eigvals(p.A + p.Bu @ Kx)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(poles)), rtol=1e-7, atol=1e-7)
    K_scipy = scipy.signal.place_poles(p.A, p.Bu, poles).gain_matrix
    np.testing.assert_allclose(Kx, -K_scipy, rtol=1e-6, atol=1e-8 * np.max(np.abs(K_scipy)))


@pytest.mark.parametrize(
    ("name", "slowest", "fastest"), [("example1", 2.0, 6.0), ("example2", 2.0, 6.0), ("slfm", 20.0, 60.0)]
)
def test_observer_gain_by_duality(name: str, slowest: float, fastest: float) -> None:
    """eig(A_g - L C_g) = poles, and L equals scipy's gain for the dual pair (A_g^T, C_g^T).

    The pole spread is kept moderate for the examples: for Example 2 with poles on -20...-60 the
    closed-loop eigenvalues are so sensitive to L that even scipy's gain (equal to ours to
    4e-9) misplaces them by 3 %; that is conditioning, not a placement error.
    """
    p = plants.preset(name)
    Ag, _, Cg = extended_matrices(p, 1)
    ng = Ag.shape[0]
    poles = -np.linspace(slowest, fastest, ng)
    L = observer_gain(Ag, Cg, poles)
    assert L.shape == (ng, 1)
    eig = np.linalg.eigvals(Ag - L @ Cg)
    np.testing.assert_allclose(np.sort(eig.real), np.sort(poles), rtol=1e-6)
    np.testing.assert_allclose(eig.imag, 0.0, atol=1e-6 * fastest)
    L_scipy = scipy.signal.place_poles(Ag.T, Cg.T, poles).gain_matrix.T
    np.testing.assert_allclose(L, L_scipy, rtol=1e-5, atol=1e-9 * np.max(np.abs(L_scipy)))


def test_place_siso_sign_convention() -> None:
    """place_siso returns K with eig(A - B K) = poles; state_feedback_gain is its negative."""
    p = plants.example1()
    K = place_siso(p.A, p.Bu, [-2.0, -3.0])
    _assert_char_poly(p.A - p.Bu @ K, [-2.0, -3.0])
    np.testing.assert_allclose(state_feedback_gain(p.A, p.Bu, [-2.0, -3.0]), -K)


def test_is_hurwitz() -> None:
    """Strict left half plane only: a pole at 0 or on the imaginary axis is not Hurwitz."""
    assert is_hurwitz(np.diag([-1.0, -2.0]))
    assert not is_hurwitz(np.diag([-1.0, 0.0]))
    assert not is_hurwitz(np.array([[0.0, 1.0], [-4.0, 0.0]]))


@pytest.mark.parametrize(
    ("poles", "match"),
    [
        ([-1.0, 1.0], "not Hurwitz"),
        ([-1.0, 0.0], "not Hurwitz"),
        ([-1.0 + 1j, -1.0 - 1j, 0.5j, -0.5j], "expected 2 poles"),
        ([-1.0], "expected 2 poles"),
        ([-1.0 + 1j, -2.0], "conjugate pairs"),
        ([-1.0, float("nan")], "non-finite"),
        (["a", "b"], "not a list of numbers"),
    ],
)
def test_bad_controller_poles_name_the_field(poles: list[object], match: str) -> None:
    """Non-Hurwitz, wrong count, unpaired complex, NaN, text: ConfigurationError on controller.poles."""
    p = plants.example1()
    with pytest.raises(ConfigurationError, match=rf"controller\.poles: .*{match}"):
        state_feedback_gain(p.A, p.Bu, poles)


@pytest.mark.parametrize("poles", [[-1.0, 2.0, -3.0], [-1.0, -2.0], [-1.0 + 1j, -2.0, -3.0]])
def test_bad_observer_poles_name_the_field(poles: list[complex]) -> None:
    """The same checks for the observer name observer.poles."""
    p = plants.example1()
    with pytest.raises(ConfigurationError, match=r"observer\.poles"):
        ExtendedStateObserver(p, 0, poles=poles)


def test_uncontrollable_pair_is_a_design_error() -> None:
    """diag(-1, -2) with B = e1: the second mode cannot be moved."""
    with pytest.raises(DesignError, match="not controllable"):
        state_feedback_gain(np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]]), [-3.0, -4.0])


def test_unobservable_pair_is_a_design_error() -> None:
    """diag(-1, -2) with C = e1^T: the second mode is invisible."""
    with pytest.raises(DesignError, match="not observable"):
        observer_gain(np.diag([-1.0, -2.0]), np.array([[1.0, 0.0]]), [-3.0, -4.0])


def test_disturbance_that_never_reaches_the_output_is_unobservable() -> None:
    """Bf = 0: the extended state d does not act on y, so (A_g, C_g) is unobservable."""
    p = plants.example1()
    blind = plants.LinearPlant(p.A, p.Bu, [[0.0], [0.0]], p.C)
    with pytest.raises(DesignError, match="not observable"):
        ExtendedStateObserver(blind, 0, poles=[-5.0] * 3)


def test_observer_needs_exactly_one_of_poles_and_gain() -> None:
    """Neither or both of poles and gain is a configuration error."""
    p = plants.example1()
    with pytest.raises(ConfigurationError, match="exactly one"):
        ExtendedStateObserver(p, 0)
    with pytest.raises(ConfigurationError, match="exactly one"):
        ExtendedStateObserver(p, 0, poles=[-5.0] * 3, gain=[1.0, 2.0, 3.0])


def test_explicit_non_hurwitz_observer_gain_is_refused() -> None:
    """An explicit L with A_g - L C_g unstable is refused, naming observer.gain."""
    with pytest.raises(ConfigurationError, match=r"observer\.gain.*not Hurwitz"):
        ExtendedStateObserver(plants.example1(), 0, gain=[0.0, 0.0, 0.0])
