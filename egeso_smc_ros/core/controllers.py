"""The four controllers of the paper behind one interface.

- :class:`GESOBC` (Li et al. 2012): u = Kx x-hat + Kf d-hat + Kr r (eq. 2-3).
- :class:`EGESOBC` (Castillo et al. 2018): u = Kx x-hat + u_g + Kr r (eq. 5-6).
- :class:`LESOSMC` (Wang et al. 2015, assumed form): sliding surface on a linear ESO with the
  reaching law sigma' = -k_s sigma - eta switch(sigma).
- :class:`EGESOSMC`, the proposed scheme: EGESO, sliding surface and reaching-phase
  elimination sigma* = sigma - sigma(0) e^(-alpha t) (eq. 20-24, 33-35, 37-39, 43-45).

Every controller maps (t, controller state, estimate, set point) to a saturated voltage and,
for the sliding-mode ones, sigma. Linear controller dynamics (the EGESOBC zeta) are exposed as a
derivative for continuous simulation and an exact ZOH step for sampled-data use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .compensator import DisturbanceCompensator, compensator_zoh
from .errors import ConfigurationError, as_finite_float
from .feedback import closed_loop_matrix, disturbance_compensation_gain, reference_state, setpoint_gain
from .observer import DERIVATIVE_READINGS, Estimate
from .plant import LinearPlant, Saturation
from .surface import SlidingSurface

SWITCHING_FUNCTIONS = ("sign", "sat")


@dataclass(frozen=True)
class ControlOutput:
    """One control evaluation.

    Attributes
    ----------
    u
        Applied (saturated) input.
    u_unsaturated
        The control law's value before saturation.
    saturated
        True when saturation changed the value.
    sigma
        Sliding variable sigma (nan for controllers without one).
    sigma_star
        sigma* of eq. 24 with reaching-phase elimination, else sigma (nan when undefined).
    """

    u: float
    u_unsaturated: float
    saturated: bool
    sigma: float = float("nan")
    sigma_star: float = float("nan")


class Controller:
    """Common interface; subclasses implement :meth:`law`."""

    name = "controller"

    def __init__(self, plant: LinearPlant, saturation: Saturation | None = None) -> None:
        self.plant = plant
        self.saturation = saturation or Saturation()
        self._x_ref_unit = reference_state(plant)
        self.t0 = 0.0

    @property
    def state_dim(self) -> int:
        """Dimension of the controller's own dynamic state."""
        return 0

    def reset(self, t0: float, estimate: Estimate, r: float) -> np.ndarray:
        """Start the controller at ``t0``; returns its initial dynamic state."""
        self.t0 = float(t0)
        return np.zeros(self.state_dim)

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        """Return (u unsaturated, sigma, sigma*)."""
        raise NotImplementedError

    def output(self, t: float, state: np.ndarray, est: Estimate, r: float) -> ControlOutput:
        """Evaluate the law and apply the saturation."""
        u_raw, sigma, sigma_star = self.law(t, state, est, r)
        u = self.saturation(u_raw)
        return ControlOutput(u, u_raw, u != u_raw, sigma, sigma_star)

    def derivative(self, state: np.ndarray, est: Estimate) -> np.ndarray:
        """Time derivative of the controller state (empty for static laws)."""
        return state

    def step(self, state: np.ndarray, est: Estimate, dt: float) -> np.ndarray:
        """Exact ZOH step of the controller state with the estimate held over ``dt``."""
        return state

    def x_ref(self, r: float) -> np.ndarray:
        """Equilibrium state for the output set point r."""
        return r * self._x_ref_unit


def _check_reading(reading: str) -> str:
    if reading not in DERIVATIVE_READINGS:
        raise ConfigurationError(
            f"disturbance_derivative: unknown reading {reading!r} (known: {', '.join(DERIVATIVE_READINGS)})"
        )
    return reading


class GESOBC(Controller):
    """u = Kx x-hat + Kf d-hat + Kr r (eq. 2 with Kf of eq. 3), on a GESO (k_d = 0)."""

    name = "GESOBC"

    def __init__(self, plant: LinearPlant, Kx: np.ndarray, saturation: Saturation | None = None) -> None:
        super().__init__(plant, saturation)
        self.Kx = np.reshape(np.asarray(Kx, dtype=float), (plant.n,))
        closed_loop_matrix(plant, self.Kx)
        self.Kf = disturbance_compensation_gain(plant, self.Kx)
        self.Kr = setpoint_gain(plant, self.Kx)

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        u = float(self.Kx @ est.x_hat) + self.Kf * float(est.d_hat[0]) + self.Kr * r
        return u, float("nan"), float("nan")


class EGESOBC(Controller):
    """u = Kx x-hat + u_g + Kr r (eq. 5), u_g from :func:`synthesize_compensator` (eq. 6)."""

    name = "EGESOBC"

    def __init__(
        self,
        plant: LinearPlant,
        Kx: np.ndarray,
        compensator: DisturbanceCompensator,
        saturation: Saturation | None = None,
        disturbance_derivative: str = "estimate_rate",
    ) -> None:
        super().__init__(plant, saturation)
        self.Kx = np.reshape(np.asarray(Kx, dtype=float), (plant.n,))
        closed_loop_matrix(plant, self.Kx)
        self.Kr = setpoint_gain(plant, self.Kx)
        self.compensator = compensator
        self.reading = _check_reading(disturbance_derivative)
        self._zoh: tuple[float, np.ndarray, np.ndarray] | None = None

    @property
    def state_dim(self) -> int:
        return self.compensator.order

    def _derivatives(self, est: Estimate) -> np.ndarray:
        """[d-hat, d-hat', d-hat'', ...] up to the order u_g needs."""
        need = self.compensator.derivative_order
        k_d = len(est.d_hat) - 1
        available = max(1, k_d) if self.reading == "estimate_rate" else k_d
        if need > available:
            raise ConfigurationError(f"EGESOBC: u_g needs d-hat^({need}) but the observer has k_d = {k_d}")
        out = np.array(est.d_hat[: need + 1], dtype=float)
        if len(out) < need + 1:
            out = np.concatenate([out, np.zeros(need + 1 - len(out))])
        if need >= 1:
            out[1] = est.disturbance_derivative(self.reading)
        return out

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        comp = self.compensator
        u_g = -float(comp.quotient @ self._derivatives(est))
        if comp.order:
            u_g -= float(comp.H[0] @ state)
        return float(self.Kx @ est.x_hat) + u_g + self.Kr * r, float("nan"), float("nan")

    def derivative(self, state: np.ndarray, est: Estimate) -> np.ndarray:
        if not self.compensator.order:
            return state
        return self.compensator.phi @ state + self.compensator.Gamma[:, 0] * float(est.d_hat[0])

    def step(self, state: np.ndarray, est: Estimate, dt: float) -> np.ndarray:
        if not self.compensator.order:
            return state
        if self._zoh is None or self._zoh[0] != dt:
            self._zoh = (dt, *compensator_zoh(self.compensator, dt))
        _, Phi, Gd = self._zoh
        return Phi @ state + Gd * float(est.d_hat[0])


class _SlidingModeController(Controller):
    """Shared surface evaluation: sigma = c (x-hat - x_ref) + c_d d-hat."""

    def __init__(
        self,
        plant: LinearPlant,
        surface: SlidingSurface,
        k_s: float,
        saturation: Saturation | None,
    ) -> None:
        super().__init__(plant, saturation)
        self.surface = surface
        self.k_s = as_finite_float(k_s, "k_s")
        if self.k_s <= 0:
            raise ConfigurationError(f"k_s: must be positive, got {self.k_s}")
        self._cA = (surface.c @ plant.A)[0]
        self._cBf = float((surface.c @ plant.Bf).item())

    def sigma(self, est: Estimate, r: float) -> float:
        return self.surface(est.x_hat, self.x_ref(r), float(est.d_hat[0]))

    def _drift(self, est: Estimate) -> float:
        """c A x-hat + c Bf d-hat: the part of sigma' the input must cancel."""
        return float(self._cA @ est.x_hat) + self._cBf * float(est.d_hat[0])


class LESOSMC(_SlidingModeController):
    """Linear-ESO sliding mode control, u = -(c Bu)^-1 [c A x + c Bf d + k_s sigma + eta s(sigma)].

    The reaching term s is ``sign`` or ``sat`` (sigma / boundary_layer). No reaching-phase
    elimination and no d-hat' term (the assumed form of Wang et al. 2015, see the notes).
    """

    name = "LESOSMC"

    def __init__(
        self,
        plant: LinearPlant,
        surface: SlidingSurface,
        k_s: float,
        eta: float = 0.0,
        switching: str = "sign",
        boundary_layer: float = 0.05,
        saturation: Saturation | None = None,
    ) -> None:
        super().__init__(plant, surface, k_s, saturation)
        self.eta = as_finite_float(eta, "eta")
        if self.eta < 0:
            raise ConfigurationError(f"eta: must be >= 0, got {self.eta}")
        if switching not in SWITCHING_FUNCTIONS:
            raise ConfigurationError(
                f"switching: unknown {switching!r} (known: {', '.join(SWITCHING_FUNCTIONS)})"
            )
        self.switching = switching
        self.boundary_layer = as_finite_float(boundary_layer, "boundary_layer")
        if self.boundary_layer <= 0:
            raise ConfigurationError(f"boundary_layer: must be positive, got {self.boundary_layer}")

    def reaching_term(self, sigma: float) -> float:
        if self.switching == "sign":
            return float(np.sign(sigma))
        return float(np.clip(sigma / self.boundary_layer, -1.0, 1.0))

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        s = self.sigma(est, r)
        u = -(self._drift(est) + self.k_s * s + self.eta * self.reaching_term(s)) / self.surface.c_bu
        return u, s, s


class EGESOSMC(_SlidingModeController):
    """The proposed EGESO-based SMC with reaching-phase elimination (eq. 20-24).

    u = -(c Bu)^-1 [c A x-hat + c Bf d-hat + c_d d-hat' + alpha sigma(0) e^(-alpha t)
    + k_s sigma*], sigma* = sigma - sigma(0) e^(-alpha t) (eq. 24), so that nominally
    sigma*' = -k_s sigma* and sigma*(0) = 0. Without reaching-phase elimination the
    sigma(0) terms vanish and sigma* = sigma.
    """

    name = "Proposed"

    def __init__(
        self,
        plant: LinearPlant,
        surface: SlidingSurface,
        k_s: float,
        alpha: float,
        reaching_phase_elimination: bool = True,
        saturation: Saturation | None = None,
        disturbance_derivative: str = "estimate_rate",
    ) -> None:
        super().__init__(plant, surface, k_s, saturation)
        self.alpha = as_finite_float(alpha, "alpha")
        if self.alpha <= 0:
            raise ConfigurationError(f"alpha: must be positive, got {self.alpha}")
        self.reaching_phase_elimination = bool(reaching_phase_elimination)
        self.reading = _check_reading(disturbance_derivative)
        self.sigma0 = 0.0

    def reset(self, t0: float, estimate: Estimate, r: float) -> np.ndarray:
        self.sigma0 = self.sigma(estimate, r) if self.reaching_phase_elimination else 0.0
        return super().reset(t0, estimate, r)

    def reaching_function(self, t: float) -> float:
        """g(t) = sigma(0) e^(-alpha t) of eq. 24 (zero without reaching-phase elimination)."""
        if not self.reaching_phase_elimination:
            return 0.0
        return self.sigma0 * float(np.exp(-self.alpha * (t - self.t0)))

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        s = self.sigma(est, r)
        g = self.reaching_function(t)
        s_star = s - g
        d_rate = est.disturbance_derivative(self.reading)
        u = (
            -(self._drift(est) + self.surface.c_d * d_rate + self.alpha * g + self.k_s * s_star)
            / self.surface.c_bu
        )
        return u, s, s_star


def equivalent_state_feedback(plant: LinearPlant, surface: SlidingSurface, k_s: float) -> np.ndarray:
    """Kx = -(c Bu)^-1 (c A + k_s c): the linear law a sliding controller with sigma' = -k_s sigma is.

    With it, the proposed law without reaching-phase elimination equals EGESOBC and LESOSMC
    with eta = 0 equals GESOBC (see the notes); also a sensible Kx for the SLFM baselines.
    """
    return (-(surface.c @ plant.A + k_s * surface.c) / surface.c_bu)[0]
