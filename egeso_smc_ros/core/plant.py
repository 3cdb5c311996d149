"""Plant models: x' = A x + Bu sat(u) + Bf d(x, t), y = C x (eq. 1).

The lumped disturbance d = d_int(x) + w(t) is an internal nonlinear term of the state plus an
external disturbance profile (the paper's d(x, w(t), t)). Presets:

- ``example1``: eq. 31-32, d = exp(x1) + w.
- ``example2``: eq. 36, d = tanh(x3) + w.
- ``slfm``: eq. 42, the Quanser SRV02 rotary flexible link, x = [theta, alpha, theta', alpha'],
  u = motor voltage, d = w on the theta' channel (Bf = e3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigurationError, as_finite_float, as_matrix

#: Below this argument exp cannot overflow (the float range ends at exp(709.78...)).
_EXP_SAFE = 709.0


def _exp(x: np.ndarray, i: int) -> float:
    """exp(x[i]); inf past the float range, without numpy's overflow warning."""
    v = x[i]
    if v < _EXP_SAFE:
        return float(np.exp(v))
    with np.errstate(over="ignore"):
        return float(np.exp(v))


def _sin(x: np.ndarray, i: int) -> float:
    """sin(x[i]); nan for an infinite argument, without numpy's invalid-value warning."""
    v = x[i]
    return math.nan if math.isinf(v) else float(np.sin(v))


#: Internal nonlinear disturbance terms d_int(x), by name; each takes the state vector.
#: Past a divergence they return inf or nan silently; the simulation's divergence check stops
#: the run there.
INTERNAL_TERMS: dict[str, Callable[[np.ndarray, int], float]] = {
    "none": lambda x, i: 0.0,
    "exp": _exp,
    "tanh": lambda x, i: float(np.tanh(x[i])),
    "sin": _sin,
}


@dataclass(frozen=True)
class InternalDisturbance:
    """Internal term d_int(x) = gain * f(x[state]) with f one of :data:`INTERNAL_TERMS`."""

    function: str = "none"
    state: int = 0
    gain: float = 1.0

    def __post_init__(self) -> None:
        if self.function not in INTERNAL_TERMS:
            known = ", ".join(sorted(INTERNAL_TERMS))
            raise ConfigurationError(
                f"plant.internal_disturbance.function: unknown {self.function!r} (known: {known})"
            )

    def __call__(self, x: np.ndarray) -> float:
        if self.function == "none":
            return 0.0
        return self.gain * INTERNAL_TERMS[self.function](x, self.state)


@dataclass(frozen=True)
class Saturation:
    """Actuator limits u in [lower, upper]; infinite bounds mean no saturation."""

    lower: float = -np.inf
    upper: float = np.inf

    def __post_init__(self) -> None:
        if not self.lower < self.upper or np.isnan(self.lower) or np.isnan(self.upper):
            raise ConfigurationError(f"saturation: need lower < upper, got [{self.lower}, {self.upper}]")

    @property
    def active(self) -> bool:
        return bool(np.isfinite(self.lower) or np.isfinite(self.upper))

    def __call__(self, u: float) -> float:
        return min(max(u, self.lower), self.upper)


@dataclass(frozen=True)
class LinearPlant:
    """SISO plant with a lumped disturbance channel (eq. 1).

    Parameters
    ----------
    A, Bu, Bf, C
        System (n x n), input (n x 1), disturbance (n x 1) and output (1 x n) matrices.
    internal
        The internal nonlinear part of the lumped disturbance, d_int(x).
    state_names
        Names of the states, used for records and joint names.
    name
        Preset name or a free label.
    """

    A: np.ndarray
    Bu: np.ndarray
    Bf: np.ndarray
    C: np.ndarray
    internal: InternalDisturbance = field(default_factory=InternalDisturbance)
    state_names: tuple[str, ...] = ()
    name: str = "custom"

    def __post_init__(self) -> None:
        A = as_matrix(self.A, "plant.A", (None, None))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ConfigurationError(f"plant.A: must be square, got {A.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "Bu", as_matrix(self.Bu, "plant.Bu", (n, 1)))
        object.__setattr__(self, "Bf", as_matrix(self.Bf, "plant.Bf", (n, 1)))
        object.__setattr__(self, "C", as_matrix(self.C, "plant.C", (1, n)))
        if not 0 <= self.internal.state < n:
            raise ConfigurationError(
                f"plant.internal_disturbance.state: index {self.internal.state} outside 0..{n - 1}"
            )
        names = tuple(self.state_names) or tuple(f"x{i + 1}" for i in range(n))
        if len(names) != n:
            raise ConfigurationError(f"plant.state_names: expected {n} names, got {len(names)}")
        object.__setattr__(self, "state_names", names)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    def disturbance(self, x: np.ndarray, w: float) -> float:
        """Lumped disturbance d(x, w) = d_int(x) + w."""
        return self.internal(x) + w

    def derivative(self, x: np.ndarray, u: float, w: float) -> np.ndarray:
        """x' = A x + Bu u + Bf d(x, w) for an already saturated input u (eq. 1).

        Past a divergence (d non-finite, e.g. exp(x1) beyond the float range) the result holds
        inf or nan, computed without numpy warnings; the divergence check then stops the run.
        """
        d = self.disturbance(x, w)
        if math.isfinite(d):
            return self.A @ x + self.Bu[:, 0] * u + self.Bf[:, 0] * d
        with np.errstate(over="ignore", invalid="ignore"):
            return self.A @ x + self.Bu[:, 0] * u + self.Bf[:, 0] * d

    def output(self, x: np.ndarray) -> float:
        """y = C x."""
        return float(self.C[0] @ x)


def example1() -> LinearPlant:
    """Example 1 of the paper, eq. 31-32: x1' = x2 + exp(x1) + w, x2' = -2 x1 - x2 + u."""
    return LinearPlant(
        A=[[0.0, 1.0], [-2.0, -1.0]],
        Bu=[[0.0], [1.0]],
        Bf=[[1.0], [0.0]],
        C=[[1.0, 0.0]],
        internal=InternalDisturbance("exp", 0),
        name="example1",
    )


def example2() -> LinearPlant:
    """Example 2 of the paper, eq. 36: third-order unstable plant, d = tanh(x3) + w."""
    return LinearPlant(
        A=[[3.0, -1.5, 0.5], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        Bu=[[2.0], [0.0], [0.0]],
        Bf=[[0.0], [0.0], [1.0]],
        C=[[0.0, 0.25, 0.75]],
        internal=InternalDisturbance("tanh", 2),
        name="example2",
    )


SLFM_STATE_NAMES = ("theta", "alpha", "theta_dot", "alpha_dot")
#: The SLFM's joints in sensor_msgs/JointState: servo = theta, tip = alpha (REP-103 rad, rad/s).
SLFM_JOINTS = ("servo", "tip")


def default_output_joint(state_names: tuple[str, ...]) -> str:
    """The joint that carries y (and r) on the loop topics: ``servo`` (theta) for the SLFM,
    ``y`` for any other plant."""
    return SLFM_JOINTS[0] if state_names == SLFM_STATE_NAMES else "y"


def slfm() -> LinearPlant:
    """Single-link flexible manipulator, eq. 42 (SI: rad, rad/s, V); y = theta, Bf = e3."""
    return LinearPlant(
        A=[
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 936.39, -41.19, 0.0],
            [0.0, -1372.6, 41.19, 0.0],
        ],
        Bu=[[0.0], [0.0], [72.4593], [-72.4593]],
        Bf=[[0.0], [0.0], [1.0], [0.0]],
        C=[[1.0, 0.0, 0.0, 0.0]],
        state_names=SLFM_STATE_NAMES,
        name="slfm",
    )


@dataclass(frozen=True)
class QuanserFlexLinkConstants:
    """Physical constants of the Quanser SRV02 (high gear) with the rotary flexible link.

    Defaults are the SRV02 + flexgauge values that reproduce eq. 42 (see the notes): motor
    resistance ``Rm`` [ohm], torque and back-EMF constants ``Kt``, ``Km``, gear ratio ``Kg``,
    gearbox and motor efficiencies ``eta_g``, ``eta_m``, viscous damping ``Beq`` [N m s/rad],
    equivalent hub inertia ``Jeq`` and link inertia ``Jl`` [kg m^2], link stiffness ``Ks``
    [N m/rad].
    """

    Rm: float = 2.6
    Kt: float = 0.00767
    Km: float = 0.00767
    Kg: float = 70.0
    eta_g: float = 0.9
    eta_m: float = 0.69
    Beq: float = 0.004
    Jeq: float = 0.001770
    Ks: float = 1.657
    Jl: float = 0.003799


def slfm_from_constants(k: QuanserFlexLinkConstants | None = None) -> LinearPlant:
    """SLFM matrices from physical constants (eq. 40-41 with the motor model of [39]).

    The motor torque is T_l = eta_g Kg eta_m Kt (V_m - Kg Km theta') / Rm, so the back-EMF adds
    to the viscous damping Beq; substituted into eq. 40-41 this gives the state model of eq. 42.
    """
    k = k or QuanserFlexLinkConstants()
    for name in ("Rm", "Kt", "Km", "Kg", "eta_g", "eta_m", "Jeq", "Ks", "Jl"):
        if as_finite_float(getattr(k, name), f"constants.{name}") <= 0:
            raise ConfigurationError(f"constants.{name}: must be positive")
    torque_per_volt = k.eta_g * k.Kg * k.eta_m * k.Kt / k.Rm
    damping = k.Beq + torque_per_volt * k.Kg * k.Km
    a32 = k.Ks / k.Jeq
    a33 = -damping / k.Jeq
    a42 = -k.Ks * (1.0 / k.Jeq + 1.0 / k.Jl)
    b3 = torque_per_volt / k.Jeq
    return LinearPlant(
        A=[[0, 0, 1, 0], [0, 0, 0, 1], [0, a32, a33, 0], [0, a42, -a33, 0]],
        Bu=[[0.0], [0.0], [b3], [-b3]],
        Bf=[[0.0], [0.0], [1.0], [0.0]],
        C=[[1.0, 0.0, 0.0, 0.0]],
        state_names=SLFM_STATE_NAMES,
        name="slfm_quanser",
    )


PRESETS: dict[str, Callable[[], LinearPlant]] = {
    "example1": example1,
    "example2": example2,
    "slfm": slfm,
    "slfm_quanser": slfm_from_constants,
}


def preset(name: str) -> LinearPlant:
    """Return a preset plant by name, or raise naming the unknown preset."""
    try:
        return PRESETS[name]()
    except KeyError:
        known = ", ".join(sorted(PRESETS))
        raise ConfigurationError(f"plant.preset: unknown {name!r} (known: {known})") from None
