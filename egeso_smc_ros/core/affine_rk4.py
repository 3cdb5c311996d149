"""Classical RK4 of the continuous closed loop by projections: the ``affine`` engine of simulate.

Every controller of the paper is an :class:`~.controllers.AffineLaw`, so the continuous closed
loop "plant + extended state observer + controller" is linear in its stacked state X,
driven by two scalar forcings, the saturated input u and the lumped disturbance e::

    X' = M X + B_u u + B_d e,        X = [x (n), z (n_g), zeta (p)],

        [ A    0             0   ]
    M = [ L C  F             0   ],   B_u = [B_u; B_g; 0],   B_d = [B_f; 0; 0],
        [ 0    Gamma e_n^T   phi ]

    e = d_int(x) + w(t),   u = sat(v),
    v = K X + k_r r(t) + k_g exp(-a (t - t0)) + k_s s(sigma),   sigma = S X + s_r r(t).

Here x' = A x + B_u u + B_f d is eq. 1, z' = F z + B_g u + L y the observer of eq. 7
(F = A_g - L C_g), zeta' = phi zeta + Gamma d-hat the EGESOBC compensator of eq. 6 (d-hat =
z[n]), and K, k_r, k_g, a, k_s, the reading of d-hat' and the surface (S, s_r) are the
controller's own coefficients (:class:`~.controllers.AffineLaw`, the sliding surface): the
control equations live in :mod:`.controllers`, this module only maps their coefficients onto X.

RK4 algebra
-----------
Classical RK4 with step h (MATLAB's ode4) evaluates the stages X_1 = X, X_2 = X + h/2 k_1,
X_3 = X + h/2 k_2, X_4 = X + h k_3 with k_i = M X_i + f_i, f_i = B_u u_i + B_d e_i, and takes
X + h/6 (k_1 + 2 k_2 + 2 k_3 + k_4). With the stage forcings held as numbers this expands
exactly to::

    X_{k+1} = Phi_4 X + h/6 [E_1 f_1 + E_2 f_2 + E_3 f_3 + E_4 f_4],                   (R1)
    Phi_4 = I + hM + (hM)^2/2 + (hM)^3/6 + (hM)^4/24,
    E_1 = I + hM + h^2 M^2/2 + h^3 M^3/4,  E_2 = 2I + hM + h^2 M^2/2,  E_3 = 2I + hM,  E_4 = I,

and the stage scalars need only projections P X_i of the stage states, P a row (K, S, or the
unit row of the state d_int reads)::

    P X_2 = P X + h/2 P M X + h/2 P f_1,                                                (R2)
    P X_3 = P X + h/2 P M X + h^2/4 P M^2 X + h^2/4 P M f_1 + h/2 P f_2,                (R3)
    P X_4 = P X + h P M X + h^2/2 P M^2 X + h^3/4 P M^3 X
                + h^3/4 P M^2 f_1 + h^2/2 P M f_2 + h P f_3.                            (R4)

The X parts of (R2)-(R4) are rows applied to X (the "stage rows" P, P + h/2 PM, ...), the f
parts scalar coefficients P M^j B_u, P M^j B_d times u_i, e_i. One step is then: read the
stage rows of X (computed by the previous step), four scalar evaluations of the law
(saturation, switching term, d_int) in plain floats, and one matrix-vector product::

    [X_{k+1}; Q X_{k+1}] = [[Phi_4, G], [Q Phi_4, Q G]] [X_k; u_1..u_4; e_1..e_4],

with G = h/6 [E_1 B_u .. E_4 B_u, E_1 B_d .. E_4 B_d] and Q the stacked stage rows. This is
the same classical RK4 as the per-stage loop of :func:`~.simulation.simulate`
(``engine="generic"``), at the same stage times t_k, t_k + h/2, t_k + h; the two agree to
round-off. Phi_4 and G are built by running the RK4 stage recursion on basis vectors (Horner
form) rather than from explicit powers of M, so that the large, non-normal observer blocks
lose no more precision than the per-stage loop does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .controllers import EGESOBC, LESOSMC, AffineLaw, Controller, _SlidingModeController
from .errors import ConfigurationError
from .observer import DERIVATIVE_READINGS, ExtendedStateObserver
from .plant import INTERNAL_TERMS, InternalDisturbance, LinearPlant, Saturation
from .result import SimulationResult
from .sampled import NANOSECONDS, period_ns, sample_time
from .surface import SlidingSurface

if TYPE_CHECKING:
    from .closed_loop import ClosedLoop

#: Steps between two divergence checks (one vectorised check over the block's samples).
DIVERGENCE_CHECK_BLOCK = 512

#: Scalar (math) versions of :data:`~.plant.INTERNAL_TERMS`; a term missing here is evaluated
#: by the plant's own function. Overflow gives inf and a domain error nan, as numpy would (but
#: without numpy's warning); the run then stops at the divergence check.
SCALAR_INTERNAL_TERMS: dict[str, Callable[[float], float]] = {
    "exp": math.exp,
    "tanh": math.tanh,
    "sin": math.sin,
}

Row = list[float]


@dataclass(frozen=True)
class AffineLoop:
    """The closed loop in affine form, X' = M X + B_u u + B_d e (see the module docstring).

    Attributes
    ----------
    n, ng, p
        Dimensions of x, z and zeta; X has N = n + ng + p entries.
    M, Bu, Bd
        System matrix (N x N), input and disturbance columns (N,).
    K
        The law's row: v = K X + r r + decay e^(-decay_rate (t - t0)) + switching_gain s(sigma).
    S, s_r
        sigma = S X + s_r r, or ``S = None`` for controllers without a sliding variable.
    D
        The observer's d-hat rate, d_hat_rate = D X (``observer.estimate``).
    internal_index
        The state d_int reads, or ``None`` without an internal disturbance.
    law
        The controller's AffineLaw the rows were built from.
    """

    n: int
    ng: int
    p: int
    M: np.ndarray
    Bu: np.ndarray
    Bd: np.ndarray
    K: np.ndarray
    S: np.ndarray | None
    s_r: float
    D: np.ndarray
    internal_index: int | None
    law: AffineLaw

    @property
    def N(self) -> int:
        """Dimension of the stacked state X."""
        return self.n + self.ng + self.p


@dataclass(frozen=True)
class RK4Tables:
    """Precomputed tables of one RK4 step h by projections (module docstring, R1-R4).

    Attributes
    ----------
    Phi
        Phi_4 (N x N).
    G
        h/6 [E_1 B_u, ..., E_4 B_u, E_1 B_d, ..., E_4 B_d] (N x 8).
    stage_rows
        Per projection row P, the X parts of P X_1..P X_4 (4 x N): P, P + h/2 PM,
        P + h/2 PM + h^2/4 PM^2, P + h PM + h^2/2 PM^2 + h^3/4 PM^3.
    forcing
        Per row P, the coefficients of u_j (``[0]``) and e_j (``[1]``) in P X_i, indexed
        ``[part, i - 2, j - 1]`` for i = 2..4, j < i (shape 2 x 3 x 3, upper part zero).
    """

    Phi: np.ndarray
    G: np.ndarray
    stage_rows: tuple[np.ndarray, ...]
    forcing: tuple[np.ndarray, ...]


def _overridden(obj: object, base: type, name: str) -> bool:
    """True when ``obj`` does not use ``base``'s ``name`` (subclass or instance override)."""
    return name in getattr(obj, "__dict__", {}) or getattr(type(obj), name) is not getattr(base, name)


def affine_engine_problem(loop: ClosedLoop) -> str | None:
    """Why the affine engine cannot run ``loop``, or ``None`` when it can.

    It can when the controller has an :meth:`~.controllers.Controller.affine_law` and is
    evaluated by the base ``law``/``output`` (the law is then exactly its coefficients), its
    sliding variable (if any) is the surface of the sliding-mode controllers, its own dynamics
    (if any) are the EGESOBC compensator, and plant, observer and saturation are the core's.
    ``reaching_term`` and ``reaching_function`` may be anything: they are called as they are.
    """
    plant, observer, controller = loop.plant, loop.observer, loop.controller
    if not isinstance(controller, Controller):
        return "the controller is not a core Controller"
    name = controller.name
    try:
        law = controller.affine_law()
    except NotImplementedError:
        return f"controller {name!r} has no affine_law()"
    if not isinstance(law, AffineLaw):
        return f"controller {name!r}: affine_law() does not return an AffineLaw"
    for method in ("law", "output"):
        if _overridden(controller, Controller, method):
            return f"controller {name!r} overrides {method}()"
    if isinstance(controller, _SlidingModeController):
        if _overridden(controller, _SlidingModeController, "sigma") or _overridden(
            controller, Controller, "x_ref"
        ):
            return f"controller {name!r} overrides sigma() or x_ref()"
        if type(controller.surface) is not SlidingSurface:
            return f"controller {name!r}: the surface is not a core SlidingSurface"
    else:
        if _overridden(controller, Controller, "sigma"):
            return f"controller {name!r} has a sigma() that is not a sliding surface"
        if law.switching_gain:
            return f"controller {name!r} switches without a sliding surface"
    if controller.state_dim and (
        not isinstance(controller, EGESOBC) or _overridden(controller, EGESOBC, "derivative")
    ):
        return f"controller {name!r} has dynamics other than the EGESOBC compensator"
    saturation = controller.saturation
    if not isinstance(saturation, Saturation) or _overridden(saturation, Saturation, "__call__"):
        return f"controller {name!r}: the saturation is not the core Saturation"
    if law.reading not in DERIVATIVE_READINGS:
        return f"controller {name!r}: unknown d-hat' reading {law.reading!r}"
    if not isinstance(plant, LinearPlant) or any(
        _overridden(plant, LinearPlant, m) for m in ("derivative", "disturbance", "output")
    ):
        return "the plant is not the core LinearPlant"
    if type(plant.internal) is not InternalDisturbance:
        return "the plant's internal disturbance is not a core InternalDisturbance"
    if not isinstance(observer, ExtendedStateObserver) or any(
        _overridden(observer, ExtendedStateObserver, m) for m in ("derivative", "estimate")
    ):
        return "the observer is not the core ExtendedStateObserver"
    return None


def affine_loop(loop: ClosedLoop) -> AffineLoop:
    """Compose plant, observer and the controller's AffineLaw into an :class:`AffineLoop`.

    Call after ``controller.reset`` (the proposed law's decay term depends on sigma(0)). The
    law's terms map onto X as ``Controller.law`` reads them: x-hat = z[:n], D_0 = d-hat =
    z[n], D_1 = z[n+1] (``observer_state``) or the d-hat rate (``estimate_rate``), D_j = z[n+j]
    for j >= 2, and the compensator state zeta.

    Raises
    ------
    ConfigurationError
        When the engine is not applicable (:func:`affine_engine_problem`), or when the law needs
        a derivative of d-hat the observer does not estimate (the message of ``Controller.law``).
    """
    problem = affine_engine_problem(loop)
    if problem is not None:
        raise ConfigurationError(f"engine: 'affine' is not applicable: {problem}")
    plant, observer, controller = loop.plant, loop.observer, loop.controller
    law = controller.affine_law()
    M, Bu, Bd = _loop_matrices(plant, observer, controller)
    D = _rate_row(plant, observer, controller.state_dim)
    K = _law_row(law, plant.n, observer, controller, D)
    S, s_r = _surface_row(controller, plant.n, observer.n, len(D))
    internal = plant.internal
    return AffineLoop(
        n=plant.n,
        ng=observer.n,
        p=controller.state_dim,
        M=M,
        Bu=Bu,
        Bd=Bd,
        K=K,
        S=S,
        s_r=s_r,
        D=D,
        internal_index=None if internal.function == "none" else internal.state,
        law=law,
    )


def _loop_matrices(
    plant: LinearPlant, observer: ExtendedStateObserver, controller: Controller
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, B_u and B_d of X' = M X + B_u u + B_d e (module docstring): the plant (eq. 1), the
    observer driven by y = C x (eq. 7) and the EGESOBC compensator driven by d-hat (eq. 6)."""
    n, ng, p = plant.n, observer.n, controller.state_dim
    N = n + ng + p
    iz, izeta = n, n + ng  # offsets of z and zeta in X
    M = np.zeros((N, N))
    M[:n, :n] = plant.A
    M[iz:izeta, :n] = observer.L @ plant.C  # L y with y = C x
    M[iz:izeta, iz:izeta] = observer.F
    if p:
        assert isinstance(controller, EGESOBC)
        M[izeta:, izeta:] = controller.compensator.phi
        M[izeta:, iz + n] = controller.compensator.Gamma[:, 0]  # d-hat = z[n]
    Bu = np.zeros(N)
    Bu[:n] = plant.Bu[:, 0]
    Bu[iz:izeta] = observer.Bg[:, 0]
    Bd = np.zeros(N)
    Bd[:n] = plant.Bf[:, 0]
    return M, Bu, Bd


def _rate_row(plant: LinearPlant, observer: ExtendedStateObserver, p: int) -> np.ndarray:
    """The d-hat rate as a row of X: z[n+1] (k_d >= 1) + L[n] (y - C_g z), as
    ``observer.estimate`` computes it."""
    n, ng = plant.n, observer.n
    D = np.zeros(n + ng + p)
    if observer.k_d >= 1:
        D[2 * n + 1] = 1.0
    D[:n] += observer.L[n, 0] * plant.C[0]
    D[n : n + ng] -= observer.L[n, 0] * observer.Cg[0]
    return D


def _law_row(
    law: AffineLaw, n: int, observer: ExtendedStateObserver, controller: Controller, D: np.ndarray
) -> np.ndarray:
    """The law's terms as a row K of X, as ``Controller.law`` reads them: x-hat = z[:n],
    D_0 = d-hat = z[n], D_1 = z[n+1] (``observer_state``) or the d-hat rate D X
    (``estimate_rate``), D_j = z[n+j] for j >= 2, and the compensator state zeta."""
    iz, izeta, i_d, k_d = n, n + observer.n, 2 * n, observer.k_d
    K = np.zeros(len(D))
    K[iz : iz + n] = law.x_hat
    m = len(law.derivatives)
    if m:
        K[i_d] += law.derivatives[0]
    if m > 1:
        available = max(1, k_d) if law.reading == "estimate_rate" else k_d
        if m - 1 > available:
            raise ConfigurationError(
                f"{controller.name}: the law needs d-hat^({m - 1}) but the observer has k_d = {k_d}"
            )
        if law.reading == "estimate_rate":
            K += law.derivatives[1] * D
        else:
            K[i_d + 1] += law.derivatives[1]
        for j in range(2, m):
            K[i_d + j] += law.derivatives[j]
    if controller.state_dim:
        K[izeta:] = law.zeta
    return K


def _surface_row(controller: Controller, n: int, ng: int, N: int) -> tuple[np.ndarray | None, float]:
    """sigma = S X + s_r r for a sliding-mode controller (``None``, 0 otherwise):
    sigma = c (x-hat - x_ref(r)) + c_d d-hat with x_ref(r) = r x_ref(1)."""
    if not isinstance(controller, _SlidingModeController):
        return None, 0.0
    c = controller.surface.c[0]
    S = np.zeros(N)
    S[n : 2 * n] = c
    S[2 * n] = controller.surface.c_d
    return S, -float(c @ controller.x_ref(1.0))


def rk4_linear_step(M: np.ndarray, h: float, X: np.ndarray, f: tuple[np.ndarray, ...]) -> np.ndarray:
    """One classical RK4 step of X' = M X + f_i (f_i the given stage forcings), column-wise."""
    k1 = M @ X + f[0]
    k2 = M @ (X + 0.5 * h * k1) + f[1]
    k3 = M @ (X + 0.5 * h * k2) + f[2]
    k4 = M @ (X + h * k3) + f[3]
    return X + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_tables(sys: AffineLoop, h: float, rows: list[np.ndarray]) -> RK4Tables:
    """Phi_4, G (R1) and the stage rows and forcing coefficients (R2-R4) of ``rows``.

    Phi_4 is the RK4 step of X' = M X applied to the identity; column i of G's u (e) block is
    the RK4 step from X = 0 with f_i = B_u (B_d) and the other stage forcings zero.
    """
    M, N = sys.M, sys.N
    zero = np.zeros((N, 1))
    Phi = rk4_linear_step(M, h, np.eye(N), (zero,) * 4)
    columns = []
    for B in (sys.Bu, sys.Bd):
        for i in range(4):
            f = tuple(B[:, None] if j == i else zero for j in range(4))
            columns.append(rk4_linear_step(M, h, zero, f)[:, 0])
    G = np.column_stack(columns)
    stage_rows, forcing = [], []
    for P in rows:
        PM = P @ M
        PM2 = PM @ M
        PM3 = PM2 @ M
        stage_rows.append(np.vstack(stage_row_values(P, PM, PM2, PM3, h)))
        table = np.zeros((2, 3, 3))
        for part, B in enumerate((sys.Bu, sys.Bd)):
            fill_forcing(table[part], h, float(P @ B), float(PM @ B), float(PM2 @ B))
        forcing.append(table)
    return RK4Tables(Phi, G, tuple(stage_rows), tuple(forcing))


def stage_row_values(P: Any, PM: Any, PM2: Any, PM3: Any, h: float) -> list[Any]:
    """The row P at the four RK4 stages, P M^k given (R2-R4): P, P (I + h/2 M), ... . Works on
    one row or on rows stacked along a leading axis (the batch engine), with the same operations."""
    hh = 0.5 * h
    return [P, P + hh * PM, P + hh * (PM + hh * PM2), P + h * (PM + hh * (PM2 + hh * PM3))]


def fill_forcing(table: np.ndarray, h: float, b0: Any, b1: Any, b2: Any) -> None:
    """One input's forcing coefficients (R2-R4) of a row into ``table`` (3, 3[, members]), from
    b_k = P M^k B: what the stage forcings f_1..f_3 add to the row's stage values."""
    hh = 0.5 * h
    table[0, 0] = hh * b0  # (R2) h/2 P f_1
    table[1, 0] = hh * hh * b1  # (R3) h^2/4 P M f_1
    table[1, 1] = hh * b0  # (R3) h/2 P f_2
    table[2, 0] = h * hh * hh * b2  # (R4) h^3/4 P M^2 f_1
    table[2, 1] = h * hh * b1  # (R4) h^2/2 P M f_2
    table[2, 2] = h * b0  # (R4) h P f_3


def _no_internal_term(v: float) -> float:
    """d_int of a plant without an internal disturbance."""
    return 0.0


def _sign(s: float) -> float:
    """float(np.sign(s)) for a float s (0 at +-0, nan at nan)."""
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0 if s == 0.0 else s


def scalar_reaching_term(controller: Controller) -> Callable[[float], float]:
    """``controller.reaching_term`` as a function of one float.

    For :class:`~.controllers.LESOSMC` it is the same ``sign``/``sat`` switching function in
    plain float arithmetic (numpy's scalar ``sign``/``clip`` cost microseconds a call, four calls
    a step; the results are identical, see the tests); any other implementation is used as is.
    """
    if isinstance(controller, LESOSMC) and not _overridden(controller, LESOSMC, "reaching_term"):
        if controller.switching == "sign":
            return _sign
        if controller.switching == "sat":
            width = controller.boundary_layer

            def sat(s: float) -> float:
                q = s / width
                return q if -1.0 <= q <= 1.0 else (-1.0 if q < -1.0 else (1.0 if q > 1.0 else q))

            return sat
    return controller.reaching_term


def scalar_internal_term(plant: LinearPlant) -> Callable[[float], float] | None:
    """d_int as a function of the one state it reads, ``None`` without an internal term."""
    internal = plant.internal
    if internal.function == "none":
        return None
    gain, i = internal.gain, internal.state
    fn = SCALAR_INTERNAL_TERMS.get(internal.function)
    if fn is None:  # a term without a scalar version: the plant's own, on a state vector
        term = INTERNAL_TERMS[internal.function]
        x = np.zeros(plant.n)

        def vector_term(v: float) -> float:
            x[i] = v
            return gain * term(x, i)

        return vector_term
    scalar = fn

    def d_int(v: float) -> float:
        try:
            value = scalar(v)
        except OverflowError:  # exp beyond the float range
            value = math.inf
        except ValueError:  # sin(+-inf)
            value = math.nan
        return gain * value

    return d_int


def sample_times(steps: int, dt: float) -> np.ndarray:
    """t_k = :func:`~.sampled.sample_time` (k, dt), k = 0..steps, vectorised and identical.

    k * period is an integer below 2^53, exact in float64, so the float division is the same
    correctly rounded quotient as Python's int / int in :func:`~.sampled.stamp_seconds`.
    """
    p = period_ns(dt)
    if steps * p < 2**53:
        return np.arange(steps + 1, dtype=np.int64) * p / NANOSECONDS
    return np.array([sample_time(k, dt) for k in range(steps + 1)])


def stage_profile(
    profile: Callable[[float], float], t: np.ndarray, t_half: np.ndarray, t_full: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``profile`` at t_k, t_k + h/2 and t_k + h, called once per distinct time.

    t_k + h is usually t_(k+1) in floating point; where it is, that value is reused.
    """
    at_t = np.array([profile(v) for v in t.tolist()], dtype=float)
    at_half = np.array([profile(v) for v in t_half.tolist()], dtype=float)
    at_full = np.empty_like(at_t)
    same = np.append(t_full[:-1] == t[1:], False)
    at_full[same] = at_t[1:][same[:-1]]
    other = np.flatnonzero(~same)
    at_full[other] = [profile(v) for v in t_full[other].tolist()]
    return at_t, at_half, at_full


def _coefficients(table: np.ndarray) -> Row:
    """The 12 forcing coefficients of one row, in the order the step loop unpacks them."""
    u, e = table
    return [
        *(u[0, 0], e[0, 0]),
        *(u[1, 0], e[1, 0], u[1, 1], e[1, 1]),
        *(u[2, 0], e[2, 0], u[2, 1], e[2, 1], u[2, 2], e[2, 2]),
    ]


def _stage_constants(
    table: np.ndarray, base: tuple[np.ndarray, np.ndarray, np.ndarray], w: tuple[np.ndarray, ...]
) -> tuple[Row, Row, Row, Row]:
    """Per-step time-known parts of one row's four stage values, as float lists.

    ``base`` holds the row's own time terms at t_k, t_k + h/2, t_k + h; the w part of e_j
    (e_j = w(t_j) + d_int) enters through the row's e coefficients (R2-R4).
    """
    c1, c2, c3, c4 = stage_constant_values(table[1], base, w)
    return c1.tolist(), c2.tolist(), c3.tolist(), c4.tolist()


def stage_constant_values(
    e: np.ndarray, base: tuple[np.ndarray, np.ndarray, np.ndarray], w: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The time-known parts of a row's four stage values: its own terms ``base`` plus the w part
    of e_j through the row's e coefficients ``e`` (3, 3[, members]) (R2-R4)."""
    w1, w2, _ = w
    c1 = base[0]
    c2 = base[1] + e[0, 0] * w1
    c3 = base[1] + e[1, 0] * w1 + e[1, 1] * w2
    c4 = base[2] + e[2, 0] * w1 + e[2, 1] * w2 + e[2, 2] * w2  # e_3 is at t_k + h/2
    return c1, c2, c3, c4


def simulate_affine(
    loop: ClosedLoop, steps: int, dt: float, X0: np.ndarray, divergence_bound: float
) -> SimulationResult:
    """Classical RK4 of the continuous closed loop, ``steps`` steps of ``dt``, by projections.

    The same RK4 as the per-stage loop of :func:`~.simulation.simulate`: same stages, stage
    times t_k, t_k + dt/2, t_k + dt, saturation, switching term and d_int, evaluated through
    (R1)-(R4) of the module docstring. The run stops at the first sample whose X is non-finite
    or reaches ``divergence_bound`` (``diverged_at`` = its time), as the per-stage loop does.

    Parameters
    ----------
    loop
        The closed loop; its controller must have been reset.
    steps, dt
        Number of steps and step; samples are t_k = sample_time(k, dt), k = 0..steps.
    X0
        Initial stacked state [x(0), z(0), zeta(0)].
    divergence_bound
        Magnitude at which a state counts as diverged.
    """
    run = _affine_run(loop, steps, dt, X0)
    t, R, r, w = run.t, run.R, run.r, run.w
    if not np.max(np.abs(X0), initial=0.0) < divergence_bound:
        return trajectory_record(run.sys, loop, t[:0], R[:0], np.zeros(0), r[0][:0], w[0][:0], float(t[0]))
    last, diverged_at, v_unsat = _affine_steps(run, steps, divergence_bound)
    m = last + 1
    return trajectory_record(
        run.sys, loop, t[:m], R[:m], np.array(v_unsat[:m]), r[0][:m], w[0][:m], diverged_at
    )


@dataclass(frozen=True)
class _AffineRun:
    """What the step loop of :func:`simulate_affine` reads: the rows R (one per sample,
    ``[u_1..u_4, e_1..e_4 | X | Q X]``, X from 8, Q X from ``pb``), the step matrix W, and per
    projection row its stage constants per step and its 12 forcing coefficients, as floats."""

    sys: AffineLoop
    t: np.ndarray
    r: tuple[np.ndarray, np.ndarray, np.ndarray]
    w: tuple[np.ndarray, np.ndarray, np.ndarray]
    R: np.ndarray
    W: np.ndarray
    pb: int
    kc: tuple[Row, Row, Row, Row]
    sc: tuple[Row, Row, Row, Row]
    ec: tuple[Row, Row, Row, Row]
    k_coef: Row
    s_coef: Row
    e_coef: Row
    w_lists: tuple[Row, Row, Row]
    switching: bool
    d_fn: Callable[[float], float] | None
    s_fn: Callable[[float], float]
    g: float
    lo: float
    hi: float
    iS: int
    iE: int


def _affine_run(loop: ClosedLoop, steps: int, dt: float, X0: np.ndarray) -> _AffineRun:
    """The set-up of :func:`simulate_affine`: the affine loop, the profiles at the stage times,
    the RK4 tables of the projection rows (the law, sigma when it switches, the state d_int
    reads) and the rows' per-step constants."""
    sys = affine_loop(loop)
    controller, law = loop.controller, sys.law
    N, h = sys.N, dt

    # Stage times formed exactly as the per-stage loop forms them, and the profiles there.
    t = sample_times(steps, dt)
    t_half = t + 0.5 * h
    t_full = t + h
    r = stage_profile(loop.setpoint, t, t_half, t_full)
    w = stage_profile(loop.disturbance, t, t_half, t_full)
    zero = np.zeros_like(t)

    def decay(times: np.ndarray) -> np.ndarray:
        if not law.decay:
            return zero
        return law.decay * np.exp(-law.decay_rate * (times - controller.t0))

    switching = bool(law.switching_gain)
    d_int = scalar_internal_term(loop.plant)
    rows = [sys.K]
    if switching:
        assert sys.S is not None
        rows.append(sys.S)
    if d_int is not None:
        assert sys.internal_index is not None
        rows.append(np.eye(N)[sys.internal_index])
    tab = rk4_tables(sys, h, rows)
    Q = np.vstack(tab.stage_rows)
    q = Q.shape[0]

    times = (t, t_half, t_full)
    no_row = ([0.0] * (steps + 1),) * 4
    zeros12 = [0.0] * 12
    kc = _stage_constants(tab.forcing[0], tuple(law.r * r[i] + decay(times[i]) for i in range(3)), w)
    sc = _stage_constants(tab.forcing[1], tuple(sys.s_r * r[i] for i in range(3)), w) if switching else no_row
    ec = _stage_constants(tab.forcing[-1], (zero, zero, zero), w) if d_int is not None else no_row

    # One row per sample: [u_1..u_4, e_1..e_4 | X | Q X]; a step maps row k to row k + 1.
    xb = 8  # X starts here
    pb = 8 + N  # Q X starts here
    R = np.zeros((steps + 1, pb + q))
    R[0, xb:pb] = X0
    R[0, pb:] = Q @ X0
    W = np.empty((N + q, 8 + N))
    W[:N, :8], W[:N, 8:] = tab.G, tab.Phi
    W[N:, :8], W[N:, 8:] = Q @ tab.G, Q @ tab.Phi
    if d_int is None:  # e = w is known in advance
        R[:, 4], R[:, 5], R[:, 6], R[:, 7] = w[0], w[1], w[1], w[2]
    w1, w2, w4 = (a.tolist() for a in w)
    return _AffineRun(
        sys=sys, t=t, r=r, w=w, R=R, W=W, pb=pb, kc=kc, sc=sc, ec=ec,
        k_coef=_coefficients(tab.forcing[0]),
        s_coef=_coefficients(tab.forcing[1]) if switching else zeros12,
        e_coef=_coefficients(tab.forcing[-1]) if d_int is not None else zeros12,
        w_lists=(w1, w2, w4), switching=switching, d_fn=d_int, s_fn=scalar_reaching_term(controller),
        g=float(law.switching_gain), lo=float(controller.saturation.lower),
        hi=float(controller.saturation.upper), iS=4, iE=q - 4,
    )  # fmt: skip


# one piece: the step loop of the affine engine in plain floats; every name it reads is a
# local of this function (split, they would become look-ups or calls at each of 14 000 steps)
def _affine_steps(run: _AffineRun, steps: int, divergence_bound: float) -> tuple[int, float | None, Row]:
    """Steps 0 .. steps - 1 of :func:`simulate_affine` (the four stages, then (R1)), checked for
    divergence once a block; returns the last recorded sample, the divergence time (``None``)
    and the law's unsaturated values v_1 per sample."""
    R, W, t, pb, xb = run.R, run.W, run.t, run.pb, 8
    kc1, kc2, kc3, kc4 = run.kc
    sc1, sc2, sc3, sc4 = run.sc
    ec1, ec2, ec3, ec4 = run.ec
    k21, k21e, k31, k31e, k32, k32e, k41, k41e, k42, k42e, k43, k43e = run.k_coef
    s21, s21e, s31, s31e, s32, s32e, s41, s41e, s42, s42e, s43, s43e = run.s_coef
    e21, e21e, e31, e31e, e32, e32e, e41, e41e, e42, e42e, e43, e43e = run.e_coef
    w1, w2, w4 = run.w_lists
    switching, s_fn, g, lo, hi, iS, iE = run.switching, run.s_fn, run.g, run.lo, run.hi, run.iS, run.iE
    has_d = run.d_fn is not None
    d_fn = run.d_fn if run.d_fn is not None else _no_internal_term
    dot = np.dot
    v_unsat: Row = []
    record_v = v_unsat.append
    d1 = d2 = d3 = d4 = 0.0
    with np.errstate(all="ignore"):  # past a divergence only; that block is discarded
        for k in range(0, steps, DIVERGENCE_CHECK_BLOCK):
            end = min(k + DIVERGENCE_CHECK_BLOCK, steps)
            for j, row, nxt in zip(range(k, end), R[k:end], R[k + 1 : end + 1], strict=True):
                P = row[pb:].tolist()
                # Stage 1 at t_k.
                v1 = P[0] + kc1[j]
                if switching:
                    v1 += g * s_fn(P[iS] + sc1[j])
                u1 = v1 if lo <= v1 <= hi else (lo if v1 < lo else (hi if v1 > hi else v1))
                if has_d:
                    d1 = d_fn(P[iE] + ec1[j])
                # Stage 2 at t_k + h/2 (R2).
                v2 = P[1] + k21 * u1 + k21e * d1 + kc2[j]
                if switching:
                    v2 += g * s_fn(P[iS + 1] + s21 * u1 + s21e * d1 + sc2[j])
                u2 = v2 if lo <= v2 <= hi else (lo if v2 < lo else (hi if v2 > hi else v2))
                if has_d:
                    d2 = d_fn(P[iE + 1] + e21 * u1 + e21e * d1 + ec2[j])
                # Stage 3 at t_k + h/2 (R3).
                v3 = P[2] + k31 * u1 + k31e * d1 + k32 * u2 + k32e * d2 + kc3[j]
                if switching:
                    v3 += g * s_fn(P[iS + 2] + s31 * u1 + s31e * d1 + s32 * u2 + s32e * d2 + sc3[j])
                u3 = v3 if lo <= v3 <= hi else (lo if v3 < lo else (hi if v3 > hi else v3))
                if has_d:
                    d3 = d_fn(P[iE + 2] + e31 * u1 + e31e * d1 + e32 * u2 + e32e * d2 + ec3[j])
                # Stage 4 at t_k + h (R4).
                v4 = P[3] + k41 * u1 + k41e * d1 + k42 * u2 + k42e * d2 + k43 * u3 + k43e * d3 + kc4[j]
                if switching:
                    s4 = P[iS + 3] + s41 * u1 + s41e * d1 + s42 * u2 + s42e * d2
                    v4 += g * s_fn(s4 + s43 * u3 + s43e * d3 + sc4[j])
                u4 = v4 if lo <= v4 <= hi else (lo if v4 < lo else (hi if v4 > hi else v4))
                row[0] = u1
                row[1] = u2
                row[2] = u3
                row[3] = u4
                if has_d:
                    x4 = P[iE + 3] + e41 * u1 + e41e * d1 + e42 * u2 + e42e * d2
                    d4 = d_fn(x4 + e43 * u3 + e43e * d3 + ec4[j])
                    row[4] = w1[j] + d1
                    row[5] = w2[j] + d2
                    row[6] = w2[j] + d3
                    row[7] = w4[j] + d4
                record_v(v1)
                dot(W, row[:pb], out=nxt[xb:])  # (R1) and the next step's Q X
            # The first sample of the block whose X is non-finite or beyond the bound.
            ok = np.max(np.abs(R[k + 1 : end + 1, xb:pb]), axis=1) < divergence_bound
            if not ok.all():
                last = k + int(np.argmin(ok))
                return last, float(t[last + 1]), v_unsat
        record_v(_last_sample(run, steps))
    return steps, None, v_unsat


def _last_sample(run: _AffineRun, steps: int) -> float:
    """The last sample: stage 1 only, recorded into its row; returns v_1."""
    R, lo, hi = run.R, run.lo, run.hi
    P = R[steps, run.pb :].tolist()
    v1 = P[0] + run.kc[0][steps]
    if run.switching:
        v1 += run.g * run.s_fn(P[run.iS] + run.sc[0][steps])
    R[steps, 0] = v1 if lo <= v1 <= hi else (lo if v1 < lo else (hi if v1 > hi else v1))
    if run.d_fn is not None:
        R[steps, 4] = run.w_lists[0][steps] + run.d_fn(P[run.iE] + run.ec[0][steps])
    return v1


def trajectory_record(
    sys: AffineLoop,
    loop: ClosedLoop,
    t: np.ndarray,
    R: np.ndarray,
    v: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    diverged_at: float | None,
) -> SimulationResult:
    """The recorded fields from the rows [u, e | X | ...], computed vectorised."""
    n, ng, N = sys.n, sys.ng, sys.N
    X = R[:, 8 : 8 + N]
    y = X[:, :n] @ loop.plant.C[0]
    sigma = X @ sys.S + sys.s_r * r if sys.S is not None else np.full(len(t), np.nan)
    return SimulationResult(
        mode="continuous",
        controller=loop.controller.name,
        n=n,
        t=t.copy(),
        x=X[:, :n].copy(),
        z=X[:, n : n + ng].copy(),
        y=y,
        r=r.copy(),
        w=w.copy(),
        d=R[:, 4].copy(),
        u=R[:, 0].copy(),
        u_unsaturated=v,
        sigma=sigma,
        sigma_star=sigma - reaching_function_values(loop.controller, t),
        d_hat_rate=X @ sys.D,
        diverged_at=diverged_at,
    )


def reaching_function_values(controller: Controller, t: np.ndarray) -> np.ndarray | float:
    """g(t) of eq. 24 at the samples t, by ``controller.reaching_function`` (base: zero)."""
    if not _overridden(controller, Controller, "reaching_function"):
        return 0.0
    fn = controller.reaching_function
    return np.array([fn(v) for v in t.tolist()], dtype=float)
