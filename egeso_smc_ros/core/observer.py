"""Extended state observer for any disturbance order k_d (eq. 4 for GESO, eq. 7-8 for EGESO).

The extended state is x_g = [x, d, d', ..., d^(k_d)] (eq. 8): a chain of integrators after d.
k_d = 0 is the GESO of Li et al. 2012 (eq. 4) and the plain linear ESO of LESOSMC.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .errors import ConfigurationError, as_matrix
from .placement import is_hurwitz, observer_gain
from .plant import LinearPlant

#: How y is held between samples in the sampled-data step: zero-order hold, or first-order
#: hold (linear between y_k and y_k+1, both known once y_k+1 arrives).
MEASUREMENT_HOLDS = ("zoh", "foh")

#: Readings of d-hat' in eqs. 34, 39 and 44 (see the notes): the observer's own d' state, or
#: the time derivative of the d-hat estimate, x_g[n]' = x_g[n+1] + L[n] (y - C x-hat).
DERIVATIVE_READINGS = ("observer_state", "estimate_rate")


def extended_matrices(plant: LinearPlant, k_d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A_g, B_g, C_g of eq. 8 for disturbance order ``k_d``."""
    n = plant.n
    ng = n + 1 + k_d
    Ag = np.zeros((ng, ng))
    Ag[:n, :n] = plant.A
    Ag[:n, n] = plant.Bf[:, 0]
    for i in range(k_d):  # d^(i)' = d^(i+1)
        Ag[n + i, n + i + 1] = 1.0
    Bg = np.zeros((ng, 1))
    Bg[:n] = plant.Bu
    Cg = np.zeros((1, ng))
    Cg[0, :n] = plant.C[0]
    return Ag, Bg, Cg


@dataclass(frozen=True)
class Estimate:
    """What the controllers read from the observer at one instant.

    Attributes
    ----------
    x_hat
        State estimate (n,).
    d_hat
        Disturbance and derivative estimates [d, d', ..., d^(k_d)] (k_d + 1,).
    d_hat_rate
        Time derivative of the d-hat estimate (reading (b) of d-hat').
    """

    x_hat: np.ndarray
    d_hat: np.ndarray
    d_hat_rate: float

    def disturbance_derivative(self, reading: str) -> float:
        """d-hat' in the chosen reading; the observer state needs k_d >= 1."""
        if reading == "estimate_rate":
            return self.d_hat_rate
        if reading == "observer_state":
            return float(self.d_hat[1]) if len(self.d_hat) > 1 else 0.0
        raise ConfigurationError(
            f"disturbance_derivative: unknown reading {reading!r} (known: {', '.join(DERIVATIVE_READINGS)})"
        )


def estimate_names(state_names: tuple[str, ...], k_d: int) -> tuple[str, ...]:
    """Names of the estimate vector (the ROS ``estimate`` message): x-hat, then d-hat, d-hat',
    d-hat'' ... (``d_hat``, ``d_dot_hat``, ``d_ddot_hat``), then the rate of d-hat."""
    derivs = ["d"] + [f"d_{'d' * j}ot" for j in range(1, k_d + 1)]
    return (*(f"{n}_hat" for n in state_names), *(f"{d}_hat" for d in derivs), "d_hat_rate")


class ExtendedStateObserver:
    """x_g' = A_g x_g + B_g u + L_g (y - C_g x_g) (eq. 7), with an exact sampled-data step.

    Parameters
    ----------
    plant
        The nominal model whose (A, Bu, Bf, C) define A_g, B_g, C_g.
    k_d
        Disturbance order (0 = GESO/linear ESO, k_d of eq. 8 = EGESO).
    poles
        n + 1 + k_d observer poles (repeated allowed), or
    gain
        an explicit L_g; exactly one of ``poles`` and ``gain`` must be given.
    measurement_hold
        ``zoh`` or ``foh``: how :meth:`step` holds y over a sample period. With a fast observer
        (large L) the ZOH lag of y, about dt/2, shows up amplified in the innovation and so in
        the rate of d-hat; FOH removes it.
    """

    def __init__(
        self,
        plant: LinearPlant,
        k_d: int,
        poles: object | None = None,
        gain: object | None = None,
        measurement_hold: str = "zoh",
    ) -> None:
        if k_d < 0:
            raise ConfigurationError(f"observer.k_d: must be >= 0, got {k_d}")
        self.plant = plant
        self.k_d = int(k_d)
        self.Ag, self.Bg, self.Cg = extended_matrices(plant, self.k_d)
        ng = self.Ag.shape[0]
        if (poles is None) == (gain is None):
            raise ConfigurationError("observer: give exactly one of 'poles' and 'gain'")
        if gain is not None:
            self.L = as_matrix(gain, "observer.gain", (ng, 1))
        else:
            self.L = observer_gain(self.Ag, self.Cg, poles)
        self.F = self.Ag - self.L @ self.Cg
        if not is_hurwitz(self.F):
            bad = np.linalg.eigvals(self.F)
            raise ConfigurationError(
                f"observer.gain: A_g - L_g C_g is not Hurwitz (eigenvalues {np.round(bad, 4)})"
            )
        if measurement_hold not in MEASUREMENT_HOLDS:
            raise ConfigurationError(
                f"observer.measurement_hold: unknown {measurement_hold!r} (known: zoh, foh)"
            )
        self.measurement_hold = measurement_hold
        self._discrete: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def n(self) -> int:
        """Dimension of the extended state, n + 1 + k_d."""
        return self.Ag.shape[0]

    def initial_state(self, x_hat0: object | None = None, y0: float | None = None) -> np.ndarray:
        """Extended state at start, disturbance states zero.

        ``x_hat0`` is ``None`` or ``"zero"`` (x-hat(0) = 0), ``"output"`` (the least-norm
        x-hat(0) with C x-hat(0) = ``y0``, the first measurement) or an explicit vector.
        """
        z = np.zeros(self.n)
        if x_hat0 is None or (isinstance(x_hat0, str) and x_hat0 == "zero"):
            return z
        if isinstance(x_hat0, str):
            if x_hat0 != "output":
                raise ConfigurationError(
                    f"observer.initial_state: unknown {x_hat0!r} (known: zero, output, or a list)"
                )
            if y0 is None or not np.isfinite(y0):
                raise ConfigurationError("observer.initial_state: 'output' needs a finite first measurement")
            z[: self.plant.n] = np.linalg.pinv(self.plant.C)[:, 0] * y0
            return z
        z[: self.plant.n] = as_matrix(x_hat0, "observer.initial_state", (self.plant.n, 1))[:, 0]
        return z

    def derivative(self, z: np.ndarray, u: float, y: float) -> np.ndarray:
        """x_g' of eq. 7 for applied input u and measured output y."""
        return self.F @ z + self.Bg[:, 0] * u + self.L[:, 0] * y

    def estimate(self, z: np.ndarray, y: float) -> Estimate:
        """Split x_g into x-hat and d-hat and compute d-hat's rate (needs the measured y)."""
        n = self.plant.n
        innovation = y - float(self.Cg[0] @ z)
        rate = (z[n + 1] if self.k_d >= 1 else 0.0) + float(self.L[n, 0]) * innovation
        return Estimate(z[:n], z[n:], float(rate))

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact discretisation of eq. 7 over ``dt`` with u held and y held (ZOH) or ramped (FOH).

        Returns (Phi, Gamma): x_g[k+1] = Phi x_g[k] + Gamma [u_k, y_k, (y_k+1 - y_k) / dt]; the
        last column is zero for ZOH.
        """
        cached = self._discrete.get(dt)
        if cached is not None:
            return cached
        ng = self.n
        # Augmented state [x_g, u, y, y'] with u' = 0, y' = slope, slope' = 0.
        M = np.zeros((ng + 3, ng + 3))
        M[:ng, :ng] = self.F
        M[:ng, ng] = self.Bg[:, 0]
        M[:ng, ng + 1] = self.L[:, 0]
        if self.measurement_hold == "foh":
            M[ng + 1, ng + 2] = 1.0
        E = scipy.linalg.expm(M * dt)
        Phi, Gamma = E[:ng, :ng], E[:ng, ng:]
        if len(self._discrete) > 64:  # irregular sample gaps (real time): keep the cache bounded
            self._discrete.clear()
        self._discrete[dt] = (Phi, Gamma)
        return Phi, Gamma

    def step(self, z: np.ndarray, u: float, y: float, dt: float, y_next: float | None = None) -> np.ndarray:
        """One exact sampled-data step of length ``dt`` with u held.

        y is held at ``y`` (ZOH) or ramps from ``y`` to ``y_next`` (FOH, ``y_next`` required).
        """
        Phi, Gamma = self.discretize(dt)
        z_next = Phi @ z + Gamma[:, 0] * u + Gamma[:, 1] * y
        if self.measurement_hold == "foh":
            if y_next is None:
                raise ConfigurationError("observer.step: first-order hold needs y_next")
            z_next = z_next + Gamma[:, 2] * ((y_next - y) / dt)
        return z_next
