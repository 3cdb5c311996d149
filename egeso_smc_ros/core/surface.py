"""Sliding surfaces sigma = c (x-hat - x_ref) + c_d d-hat (eq. 13, 20, 33, 37, 43)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError, as_finite_float, as_matrix
from .plant import LinearPlant


@dataclass(frozen=True)
class SlidingSurface:
    """sigma = c (x - x_ref) + c_d d, with c (1 x n) and c_d scalar.

    c Bu must be non-zero: the equivalent control divides by it.
    """

    c: np.ndarray
    c_d: float
    c_bu: float

    def __call__(self, x_hat: np.ndarray, x_ref: np.ndarray, d_hat: float) -> float:
        return float(self.c[0] @ (x_hat - x_ref)) + self.c_d * d_hat


def output_surface(plant: LinearPlant, c1: float) -> SlidingSurface:
    """sigma = c1 (y - r) + y' with y' = C A x + C Bf d: c = c1 C + C A, c_d = C Bf.

    This is eq. 20 for Example 1 (c = [c1, 1], c_d = 1) and eq. 37 for Example 2.
    """
    c1 = as_finite_float(c1, "surface.c1")
    if c1 <= 0:
        raise ConfigurationError(f"surface.c1: must be positive for a stable surface, got {c1}")
    c = c1 * plant.C + plant.C @ plant.A
    return explicit_surface(plant, c, float((plant.C @ plant.Bf).item()))


def explicit_surface(plant: LinearPlant, c: object, c_d: object) -> SlidingSurface:
    """sigma with explicit c and c_d (eq. 43 for the SLFM: c = [5, -24.3847, 1, -0.2], c_d = 1)."""
    c_row = as_matrix(c, "surface.c", (1, plant.n))
    c_bu = float((c_row @ plant.Bu).item())
    if abs(c_bu) < 1e-12:
        raise ConfigurationError("surface.c: c Bu = 0, the equivalent control is undefined")
    return SlidingSurface(c_row, as_finite_float(c_d, "surface.c_d"), c_bu)
