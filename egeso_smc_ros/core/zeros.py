"""Invariant zeros of a SISO triple and the disturbance-derivative order k_d (Sec. 3.1, eq. 8)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .errors import ConfigurationError


def invariant_zeros(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float = 0.0) -> np.ndarray:
    """Finite invariant zeros of (A, B, C, D) from the Rosenbrock system pencil.

    The zeros are the finite generalized eigenvalues s of
    ``[[A, B], [C, D]] v = s [[I, 0], [0, 0]] v``.
    """
    A = np.atleast_2d(A)
    B = np.reshape(B, (A.shape[0], -1))
    C = np.reshape(C, (-1, A.shape[0]))
    n, m = A.shape[0], B.shape[1]
    p = C.shape[0]
    if p != m:
        raise ConfigurationError(f"invariant_zeros: needs a square system, got {p}x{m}")
    M = np.block([[A, B], [C, np.full((p, m), D)]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    alpha, beta = scipy.linalg.eig(M, N, right=False, homogeneous_eigvals=True)
    scale = np.maximum(np.abs(alpha), 1.0)
    finite = np.abs(beta) > 1e-9 * scale
    zeros = alpha[finite] / beta[finite]
    return np.sort_complex(zeros)


@dataclass(frozen=True)
class ZeroClassification:
    """Zeros of a triple split as in Sec. 3.1: minimum phase, non-minimum phase, imaginary axis."""

    minimum_phase: np.ndarray
    non_minimum_phase: np.ndarray
    imaginary_axis: np.ndarray

    @property
    def total(self) -> int:
        """m^tot: the number of zeros counted with multiplicity."""
        return len(self.minimum_phase) + len(self.non_minimum_phase) + len(self.imaginary_axis)


def classify_zeros(zeros: np.ndarray, tol: float = 1e-8) -> ZeroClassification:
    """Split zeros by the sign of their real part; |Re| <= tol (relative) is the imaginary axis."""
    zeros = np.asarray(zeros, dtype=complex)
    axis_tol = tol * np.maximum(1.0, np.abs(zeros))
    on_axis = np.abs(zeros.real) <= axis_tol
    return ZeroClassification(
        minimum_phase=zeros[(zeros.real < 0) & ~on_axis],
        non_minimum_phase=zeros[(zeros.real > 0) & ~on_axis],
        imaginary_axis=zeros[on_axis],
    )


@dataclass(frozen=True)
class DisturbanceOrder:
    """k_d of eq. 8 with the zero classifications it came from."""

    k_d: int
    input_zeros: ZeroClassification
    disturbance_zeros: ZeroClassification
    assumption2_holds: bool


def disturbance_order(
    A: np.ndarray, Bu: np.ndarray, Bf: np.ndarray, C: np.ndarray, override: int | None = None
) -> DisturbanceOrder:
    """k_d = max(0, m_f^tot - m_u^tot) of eq. 8, or ``override`` when given.

    The zeros of a SISO triple do not move under state feedback, so (A, Bu, C) gives the same
    counts as (A + Bu Kx, Bu, C). Warns when Assumption 2 fails (zeros of (A, Bu, C) on the
    imaginary axis), as it does for the SLFM.
    """
    zu = classify_zeros(invariant_zeros(A, Bu, C))
    zf = classify_zeros(invariant_zeros(A, Bf, C))
    holds = len(zu.imaginary_axis) == 0
    if not holds:
        warnings.warn(
            "Assumption 2 fails: (A, Bu, C) has zeros on the imaginary axis "
            f"{np.round(zu.imaginary_axis, 4)}; k_d from eq. 8 may not suit, set it explicitly",
            stacklevel=2,
        )
    k_d = max(0, zf.total - zu.total)
    if override is not None:
        if isinstance(override, bool) or not isinstance(override, (int, np.integer)) or override < 0:
            raise ConfigurationError(f"observer.k_d: must be a non-negative integer, got {override!r}")
        k_d = int(override)
    return DisturbanceOrder(k_d, zu, zf, holds)
