"""Pole placement for single-input systems, repeated poles allowed (Ackermann's formula).

``scipy.signal.place_poles`` refuses a pole repeated more than rank(B) times, yet the paper
places every observer pole at -5. Ackermann's formula has no such limit for SISO pairs.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigurationError, DesignError


def _check_poles(poles: object, n: int, name: str) -> np.ndarray:
    try:
        p = np.atleast_1d(np.asarray(poles, dtype=complex))
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name}: not a list of numbers") from None
    if p.ndim != 1 or len(p) != n:
        raise ConfigurationError(f"{name}: expected {n} poles, got {p.size}")
    if not np.all(np.isfinite(p)):
        raise ConfigurationError(f"{name}: contains non-finite poles")
    if np.any(p.real >= 0):
        raise ConfigurationError(f"{name}: not Hurwitz, poles {p[p.real >= 0]} have Re >= 0")
    coeffs = np.poly(p)
    if np.max(np.abs(coeffs.imag)) > 1e-9 * np.max(np.abs(coeffs)):
        raise ConfigurationError(f"{name}: complex poles must come in conjugate pairs")
    return p


def controllability_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """[B, A B, ..., A^(n-1) B]."""
    n = A.shape[0]
    cols = [B.reshape(n, -1)]
    for _ in range(n - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def place_siso(A: np.ndarray, B: np.ndarray, poles: object, name: str = "poles") -> np.ndarray:
    """Row gain K (1 x n) with eig(A - B K) = poles (Ackermann), repeated poles allowed.

    Raises
    ------
    ConfigurationError
        If the pole set is malformed or not Hurwitz (``name`` is the field reported).
    DesignError
        If (A, B) is not controllable.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, 1)
    p = _check_poles(poles, n, name)
    ctrb = controllability_matrix(A, B)
    # Scale-aware rank test: a badly scaled but controllable pair must not be refused.
    s = np.linalg.svd(ctrb, compute_uv=False)
    if s[-1] <= 1e-12 * s[0]:
        raise DesignError(
            f"{name}: the pair is not controllable (cond = {s[0] / max(s[-1], 1e-300):.2e}): no pole set "
            "can be placed; check the matrices, or give the gain itself instead of poles"
        )
    coeffs = np.real(np.poly(p))
    phi = np.zeros_like(A)
    for c in coeffs:  # Horner: phi(A) = A^n + a1 A^(n-1) + ... + an I
        phi = phi @ A + c * np.eye(n)
    e_n = np.zeros((1, n))
    e_n[0, -1] = 1.0
    return e_n @ np.linalg.solve(ctrb, phi)


def state_feedback_gain(A: np.ndarray, Bu: np.ndarray, poles: object) -> np.ndarray:
    """Kx (1 x n) for u = Kx x, so that eig(A + Bu Kx) = poles (the paper's sign convention)."""
    return -place_siso(A, Bu, poles, name="controller.poles")


def observer_gain(A: np.ndarray, C: np.ndarray, poles: object) -> np.ndarray:
    """L (n x 1) with eig(A - L C) = poles, by duality; raises if (A, C) is unobservable."""
    A = np.asarray(A, dtype=float)
    try:
        return place_siso(A.T, np.asarray(C, dtype=float).reshape(1, -1).T, poles, "observer.poles").T
    except DesignError as exc:
        raise DesignError(str(exc).replace("not controllable", "not observable")) from None


def is_hurwitz(M: np.ndarray) -> bool:
    """True when every eigenvalue of M has a negative real part."""
    return bool(np.all(np.linalg.eigvals(M).real < 0))
