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


@dataclass(frozen=True)
class AffineLaw:
    """A control law in coefficient form; every controller of the paper is one.

    u = x_hat . x-hat + sum_j derivatives[j] D_j + zeta . zeta + r r + decay e^(-decay_rate (t - t0))
        + switching_gain s(sigma),

    where D_0 = d-hat, D_1 = d-hat' in the controller's reading (``observer_state`` or
    ``estimate_rate``), D_j = the observer's d-hat^(j) for j >= 2, and s is the reaching term of
    LESOSMC (``sign`` or ``sat``) of sigma = c (x-hat - x_ref r) + c_d d-hat. Simulators can
    compose it with the observer and the plant into one matrix.
    """

    x_hat: np.ndarray
    derivatives: np.ndarray
    zeta: np.ndarray
    r: float
    reading: str = "observer_state"
    decay: float = 0.0
    decay_rate: float = 0.0
    switching_gain: float = 0.0


class Controller:
    """Common interface; subclasses build an :class:`AffineLaw` (their equation, in one place)."""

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

    def continue_from(self, previous: Controller) -> None:
        """Take over a running controller's start time (used when gains change mid-run)."""
        self.t0 = previous.t0

    def affine_law(self) -> AffineLaw:
        """The law in coefficient form (valid after :meth:`reset`)."""
        raise NotImplementedError

    def sigma(self, est: Estimate, r: float) -> float:
        """The sliding variable (nan for controllers without one)."""
        return float("nan")

    def reaching_term(self, sigma: float) -> float:
        """s(sigma) of the reaching law (zero for controllers without one)."""
        return 0.0

    def reaching_function(self, t: float) -> float:
        """g(t) of eq. 24 (zero without reaching-phase elimination)."""
        return 0.0

    def law(self, t: float, state: np.ndarray, est: Estimate, r: float) -> tuple[float, float, float]:
        """Return (u unsaturated, sigma, sigma*) by evaluating :meth:`affine_law`."""
        law = self.affine_law()
        m = len(law.derivatives)
        u = float(law.x_hat @ est.x_hat) + law.r * r
        if m:
            u += law.derivatives[0] * float(est.d_hat[0])
        if m > 1:
            k_d = len(est.d_hat) - 1
            available = max(1, k_d) if law.reading == "estimate_rate" else k_d
            if m - 1 > available:
                raise ConfigurationError(
                    f"{self.name}: the law needs d-hat^({m - 1}) but the observer has k_d = {k_d}"
                )
            u += law.derivatives[1] * est.disturbance_derivative(law.reading)
            u += float(law.derivatives[2:] @ est.d_hat[2:m])
        if len(law.zeta):
            u += float(law.zeta @ state)
        if law.decay:
            u += law.decay * float(np.exp(-law.decay_rate * (t - self.t0)))
        sigma = self.sigma(est, r)
        if law.switching_gain:
            u += law.switching_gain * self.reaching_term(sigma)
        return u, sigma, sigma - self.reaching_function(t)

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
        self._law = AffineLaw(self.Kx, np.array([self.Kf]), np.zeros(0), self.Kr)

    def affine_law(self) -> AffineLaw:
        return self._law


class EGESOBC(Controller):
    """u = Kx x-hat + u_g + Kr r (eq. 5), u_g = -sum q_j d-hat^(j) - H zeta (eq. 6).

    The compensator comes from :func:`~.compensator.synthesize_compensator`.
    """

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
        self._law = AffineLaw(
            self.Kx, -compensator.quotient, -compensator.H[0], self.Kr, reading=self.reading
        )
        self._zoh: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def state_dim(self) -> int:
        return self.compensator.order

    def affine_law(self) -> AffineLaw:
        return self._law

    def derivative(self, state: np.ndarray, est: Estimate) -> np.ndarray:
        if not self.compensator.order:
            return state
        return self.compensator.phi @ state + self.compensator.Gamma[:, 0] * float(est.d_hat[0])

    def step(self, state: np.ndarray, est: Estimate, dt: float) -> np.ndarray:
        if not self.compensator.order:
            return state
        if dt not in self._zoh:
            if len(self._zoh) > 64:  # irregular sample gaps: keep the cache bounded
                self._zoh.clear()
            self._zoh[dt] = compensator_zoh(self.compensator, dt)
        Phi, Gd = self._zoh[dt]
        return Phi @ state + Gd * float(est.d_hat[0])


class _SlidingModeController(Controller):
    """sigma = c (x-hat - x_ref) + c_d d-hat and the equivalent control that makes
    sigma' = -k_s sigma: u_eq = -(c Bu)^-1 [(c A + k_s c) x-hat + (c Bf + k_s c_d) d-hat
    - k_s c x_ref r] (eq. 17-18, 21-22 in generic form)."""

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
        c, cbu = surface.c[0], surface.c_bu
        self._x_hat_gain = -(c @ plant.A + self.k_s * c) / cbu
        self._d_hat_gain = -(float((surface.c @ plant.Bf).item()) + self.k_s * surface.c_d) / cbu
        self._r_gain = self.k_s * float(c @ self._x_ref_unit) / cbu

    def sigma(self, est: Estimate, r: float) -> float:
        return self.surface(est.x_hat, self.x_ref(r), float(est.d_hat[0]))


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
        self._law = AffineLaw(
            self._x_hat_gain,
            np.array([self._d_hat_gain]),
            np.zeros(0),
            self._r_gain,
            switching_gain=-self.eta / surface.c_bu,
        )

    def affine_law(self) -> AffineLaw:
        return self._law

    def reaching_term(self, sigma: float) -> float:
        if self.switching == "sign":
            return float(np.sign(sigma))
        return float(np.clip(sigma / self.boundary_layer, -1.0, 1.0))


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
        self._law = self._make_law()

    def _make_law(self) -> AffineLaw:
        # The sigma(0) terms: -(c Bu)^-1 [alpha g - k_s g] with g = sigma(0) e^(-alpha t).
        return AffineLaw(
            self._x_hat_gain,
            np.array([self._d_hat_gain, -self.surface.c_d / self.surface.c_bu]),
            np.zeros(0),
            self._r_gain,
            reading=self.reading,
            decay=-(self.alpha - self.k_s) * self.sigma0 / self.surface.c_bu,
            decay_rate=self.alpha,
        )

    def reset(self, t0: float, estimate: Estimate, r: float) -> np.ndarray:
        self.sigma0 = self.sigma(estimate, r) if self.reaching_phase_elimination else 0.0
        self._law = self._make_law()
        return super().reset(t0, estimate, r)

    def continue_from(self, previous: Controller) -> None:
        """Keep the running elimination term sigma(0) e^(-alpha t): re-tuning must not restart it."""
        super().continue_from(previous)
        self.sigma0 = getattr(previous, "sigma0", 0.0) if self.reaching_phase_elimination else 0.0
        self._law = self._make_law()

    def affine_law(self) -> AffineLaw:
        return self._law

    def reaching_function(self, t: float) -> float:
        """g(t) = sigma(0) e^(-alpha t) of eq. 24 (zero without reaching-phase elimination)."""
        if not self.reaching_phase_elimination:
            return 0.0
        return self.sigma0 * float(np.exp(-self.alpha * (t - self.t0)))


def equivalent_state_feedback(plant: LinearPlant, surface: SlidingSurface, k_s: float) -> np.ndarray:
    """Kx = -(c Bu)^-1 (c A + k_s c): the linear law a sliding controller with sigma' = -k_s sigma is.

    With it, the proposed law without reaching-phase elimination equals EGESOBC and LESOSMC
    with eta = 0 equals GESOBC (see the notes); also a sensible Kx for the SLFM baselines.
    """
    return (-(surface.c @ plant.A + k_s * surface.c) / surface.c_bu)[0]
