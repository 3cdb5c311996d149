"""EGESOBC disturbance compensator u_g of Castillo et al. 2018 (eq. 5-6), from the matrices.

With C (sI - A-bar)^-1 Bu = N_u / D and C (sI - A-bar)^-1 Bf = N_f / D, perfect rejection of d
from y needs U_g(s) = -[N_f(s) / N_u(s)] D-hat(s). Polynomial division N_f = Q N_u + R gives

- the quotient Q (degree k_d), acting on d-hat, d-hat', ..., d-hat^(deg Q);
- the strictly proper remainder R / N_u, realised by the compensator of eq. 6,
  zeta' = phi zeta + Gamma d-hat, eta-hat = H zeta, with eig(phi) = the zeros of N_u.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .errors import ConfigurationError, DesignError
from .feedback import closed_loop_matrix
from .plant import LinearPlant
from .zeros import classify_zeros, invariant_zeros

#: How the remainder R / N_u is realised when N_u has zeros on the imaginary axis.
REMAINDER_MODES = ("exact", "damped", "drop")


def numerator(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Numerator N(s) of C (sI - A)^-1 B, for the monic denominator det(sI - A).

    N(s) = g prod (s - z_i) over the invariant zeros z_i, with the high-frequency gain g the
    first non-zero Markov parameter C A^(r-1) B (r the relative degree, r = n - #zeros).
    """
    z = invariant_zeros(A, B, C)
    n = A.shape[0]
    r = n - len(z)
    g = float((C @ np.linalg.matrix_power(A, r - 1) @ B).item())
    return g * np.real(np.poly(z)) if len(z) else np.array([g])


@dataclass(frozen=True)
class DisturbanceCompensator:
    """u_g = -sum_j q_j d-hat^(j) - H zeta, zeta' = phi zeta + Gamma d-hat (eq. 5-6).

    Attributes
    ----------
    quotient
        q_0, q_1, ... (ascending powers of s): weights of d-hat, d-hat', ...
    phi, Gamma, H
        Compensator realisation (p x p, p x 1, 1 x p); p = 0 when the remainder vanishes.
    """

    quotient: np.ndarray
    phi: np.ndarray
    Gamma: np.ndarray
    H: np.ndarray

    @property
    def order(self) -> int:
        """p, the dimension of zeta."""
        return self.phi.shape[0]

    @property
    def derivative_order(self) -> int:
        """The highest derivative of d-hat that u_g needs (deg Q)."""
        return len(self.quotient) - 1


def synthesize_compensator(
    plant: LinearPlant,
    Kx: np.ndarray,
    remainder: str = "exact",
    damping: float = 0.7,
) -> DisturbanceCompensator:
    """Build u_g for A-bar = A + Bu Kx by polynomial division (the notes' method).

    Parameters
    ----------
    remainder
        ``exact`` realises R / N_u as it is; ``damped`` replaces each imaginary-axis factor
        s^2 + w^2 of N_u by s^2 + 2 damping w s + w^2 (same DC gain), so the compensator does not
        ring forever; ``drop`` leaves the remainder out.
    damping
        Damping ratio used by ``damped``.
    """
    if remainder not in REMAINDER_MODES:
        raise ConfigurationError(
            f"compensator.remainder: unknown {remainder!r} (known: {', '.join(REMAINDER_MODES)})"
        )
    if not 0.0 < damping <= 1.0:
        raise ConfigurationError(f"compensator.damping: must be in (0, 1], got {damping}")
    Abar = closed_loop_matrix(plant, Kx)
    Nu = numerator(Abar, plant.Bu, plant.C)
    Nf = numerator(Abar, plant.Bf, plant.C)
    if len(Nf) >= len(Nu):
        Q, R = np.polydiv(Nf, Nu)
    else:
        Q, R = np.zeros(1), Nf
    quotient = Q[::-1].copy()
    R = np.trim_zeros(np.where(np.abs(R) > 1e-10 * np.max(np.abs(Nf)), R, 0.0), "f")
    p = len(Nu) - 1
    if len(R) == 0 or p == 0 or remainder == "drop":
        empty = np.zeros((0, 0))
        return DisturbanceCompensator(quotient, empty, np.zeros((0, 1)), np.zeros((1, 0)))

    zu = classify_zeros(np.roots(Nu))
    if len(zu.non_minimum_phase):
        raise DesignError(
            f"compensator: N_u has non-minimum-phase zeros {np.round(zu.non_minimum_phase, 4)}; "
            "R / N_u is unstable, use remainder: drop"
        )
    den = Nu / Nu[0]
    if len(zu.imaginary_axis):
        if remainder == "exact":
            warnings.warn(
                "compensator: N_u has imaginary-axis zeros "
                f"{np.round(zu.imaginary_axis, 4)}; the exact remainder rings forever "
                "(remainder: damped or drop avoids it)",
                stacklevel=2,
            )
        else:
            den = np.real(np.poly(zu.minimum_phase))
            for z in zu.imaginary_axis:
                if abs(z) < 1e-9:
                    raise DesignError("compensator: N_u has a zero at s = 0; use remainder: drop")
                if z.imag > 0:
                    w = abs(z)
                    den = np.polymul(den, [1.0, 2 * damping * w, w * w])
    num = R / Nu[0]
    # Controllable canonical form of num(s) / den(s), den monic of degree p.
    phi = np.zeros((p, p))
    phi[:-1, 1:] = np.eye(p - 1)
    phi[-1, :] = -den[1:][::-1]
    Gamma = np.zeros((p, 1))
    Gamma[-1, 0] = 1.0
    H = np.zeros((1, p))
    H[0, : len(num)] = num[::-1]
    return DisturbanceCompensator(quotient, phi, Gamma, H)


def compensator_zoh(comp: DisturbanceCompensator, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold step of zeta' = phi zeta + Gamma d-hat: (Phi, Gamma_d)."""
    p = comp.order
    M = np.zeros((p + 1, p + 1))
    M[:p, :p] = comp.phi
    M[:p, p:] = comp.Gamma
    E = scipy.linalg.expm(M * dt)
    return E[:p, :p], E[:p, p]
