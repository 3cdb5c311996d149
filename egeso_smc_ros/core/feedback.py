"""State-feedback design quantities: closed-loop matrix, Kf of eq. 3, set-point gain."""

from __future__ import annotations

import numpy as np

from .errors import DesignError
from .placement import is_hurwitz
from .plant import LinearPlant


def closed_loop_matrix(plant: LinearPlant, Kx: np.ndarray) -> np.ndarray:
    """A-bar = A + Bu Kx (Sec. 3.1, criterion 1); raises if it is not Hurwitz."""
    Abar = plant.A + plant.Bu @ np.reshape(Kx, (1, plant.n))
    if not is_hurwitz(Abar):
        eig = np.round(np.linalg.eigvals(Abar), 4)
        raise DesignError(
            f"controller.state_feedback: A + Bu Kx is not Hurwitz (eigenvalues {eig}); "
            "give state_feedback.poles in the open left half-plane instead of this gain"
        )
    return Abar


def _dc_gain(plant: LinearPlant, Abar: np.ndarray, B: np.ndarray) -> float:
    return float((plant.C @ np.linalg.solve(Abar, B))[0, 0])


def disturbance_compensation_gain(plant: LinearPlant, Kx: np.ndarray) -> float:
    """Kf = -[C A-bar^-1 Bu]^-1 C A-bar^-1 Bf (eq. 3)."""
    Abar = closed_loop_matrix(plant, Kx)
    gu = _dc_gain(plant, Abar, plant.Bu)
    if abs(gu) < 1e-12:
        raise DesignError("controller: C A-bar^-1 Bu = 0, the output cannot be regulated (zero at s = 0)")
    return -_dc_gain(plant, Abar, plant.Bf) / gu


def setpoint_gain(plant: LinearPlant, Kx: np.ndarray) -> float:
    """Kr = -[C A-bar^-1 Bu]^-1, so that u = Kx x + Kr r gives y -> r without disturbance."""
    Abar = closed_loop_matrix(plant, Kx)
    gu = _dc_gain(plant, Abar, plant.Bu)
    if abs(gu) < 1e-12:
        raise DesignError("controller: C A-bar^-1 Bu = 0, the set point cannot be reached")
    return -1.0 / gu


def reference_state(plant: LinearPlant) -> np.ndarray:
    """Equilibrium state per unit output set point: A x_ref + Bu u_ref = 0, C x_ref = 1.

    For the SLFM this is e1 (theta = r, everything else at rest).
    """
    n = plant.n
    M = np.block([[plant.A, plant.Bu], [plant.C, np.zeros((1, 1))]])
    rhs = np.zeros(n + 1)
    rhs[-1] = 1.0
    if abs(np.linalg.det(M)) < 1e-12 * max(1.0, np.linalg.norm(M) ** (n + 1)):
        raise DesignError("setpoint: the plant has a zero at s = 0, no equilibrium reaches y = r")
    return np.linalg.solve(M, rhs)[:n]
