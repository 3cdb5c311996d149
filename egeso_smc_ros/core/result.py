"""The recorded trajectory of one simulation run, and its indices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import overshoot, performance_indices, settling_time


@dataclass
class SimulationResult:
    """Recorded trajectory, one row per sample instant t_k = k dt."""

    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    y: np.ndarray
    r: np.ndarray
    w: np.ndarray
    d: np.ndarray
    u: np.ndarray
    u_unsaturated: np.ndarray
    sigma: np.ndarray
    sigma_star: np.ndarray
    d_hat_rate: np.ndarray
    mode: str
    controller: str
    n: int
    diverged_at: float | None = None

    @property
    def e(self) -> np.ndarray:
        """Tracking error e = y - r."""
        return self.y - self.r

    @property
    def x_hat(self) -> np.ndarray:
        return self.z[:, : self.n]

    @property
    def d_hat(self) -> np.ndarray:
        return self.z[:, self.n]

    @property
    def saturated(self) -> np.ndarray:
        return self.u != self.u_unsaturated

    def indices(self) -> dict[str, float]:
        """IAE, ISE, ITAE, ITSE and control ITAE (see :mod:`.metrics`)."""
        return performance_indices(self.t, self.e, self.u)

    def summary(self, transient_end: float | None = None) -> dict[str, float]:
        """Indices plus overshoot [%], 2 % settling time [s], peak |u| and peak |x2|.

        Overshoot and settling time are taken over [0, ``transient_end``) (default: the whole
        run), so that a later disturbance does not count as overshoot of the step.
        """
        out = self.indices()
        mask = self.t < transient_end if transient_end is not None else np.ones_like(self.t, bool)
        r_final = float(self.r[mask][-1])
        y0 = float(self.y[0])
        out["overshoot_percent"] = overshoot(self.t[mask], self.y[mask], r_final, y0)
        out["settling_time_s"] = settling_time(self.t[mask], self.y[mask], r_final, y0)
        out["peak_abs_u"] = float(np.max(np.abs(self.u)))
        if self.n >= 2:
            out["peak_abs_x2"] = float(np.max(np.abs(self.x[:, 1])))
        return out
