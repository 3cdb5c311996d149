"""Fixed-step simulation of the closed loop: plant, observer and controller.

Two modes:

- ``continuous``: plant, observer and controller dynamics integrated together by classical RK4
  (MATLAB's ode4), the controller evaluated at every stage, as the paper's Simulink models did.
- ``sampled``: the plant is integrated by RK4 with the input u and the external disturbance w
  held (zero-order hold) over each sample period; the observer and the controller are stepped
  exactly (ZOH) at the sample instants. This is what the ROS nodes do (:mod:`.sampled`).

A trajectory that leaves the finite range stops the run; the result records when.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from .affine_rk4 import affine_engine_problem, simulate_affine
from .controllers import Controller, ControlOutput
from .errors import ConfigurationError
from .integrators import rk4_step  # noqa: F401  (re-exported: simulation.rk4_step)
from .metrics import overshoot, performance_indices, settling_time
from .observer import Estimate, ExtendedStateObserver
from .plant import LinearPlant
from .profiles import Constant, Profile
from .sampled import SampledController, SampledObserver, SampledPlant, sample_time

SIMULATION_MODES = ("continuous", "sampled")
#: Engines of the continuous mode: ``auto`` (affine when applicable, else generic), ``affine``
#: (RK4 by projections, :mod:`.affine_rk4`) and ``generic`` (the per-stage reference loop).
SIMULATION_ENGINES = ("auto", "affine", "generic")
#: Any state beyond this magnitude counts as divergence (well before float overflow).
DIVERGENCE_BOUND = 1e12


@dataclass
class ClosedLoop:
    """Everything one run needs.

    Parameters
    ----------
    plant, observer, controller
        The true plant, the extended state observer and the controller reading it.
    setpoint, disturbance
        r(t) and the external disturbance w(t).
    x0
        Plant initial state.
    x_hat0
        Observer start: ``None``/``"zero"``, ``"output"`` (C x-hat(0) = y(0)) or a vector
        (disturbance states start at zero).
    """

    plant: LinearPlant
    observer: ExtendedStateObserver
    controller: Controller
    setpoint: Profile = field(default_factory=Constant)
    disturbance: Profile = field(default_factory=Constant)
    x0: np.ndarray | None = None
    x_hat0: np.ndarray | str | None = None

    def initial_states(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.plant.n
        x0 = np.zeros(n) if self.x0 is None else np.asarray(self.x0, dtype=float).reshape(n)
        if not np.all(np.isfinite(x0)):
            raise ConfigurationError("initial_state: contains non-finite entries")
        return x0, self.observer.initial_state(self.x_hat0, self.plant.output(x0))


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


class _Recorder:
    """Preallocated arrays filled sample by sample."""

    def __init__(self, steps: int, n: int, nz: int) -> None:
        self.k = 0
        self.t = np.empty(steps)
        self.x = np.empty((steps, n))
        self.z = np.empty((steps, nz))
        self.scalars = np.empty((steps, 9))

    def add(
        self,
        t: float,
        x: np.ndarray,
        z: np.ndarray,
        y: float,
        r: float,
        w: float,
        d: float,
        out: ControlOutput,
        est: Estimate,
    ) -> None:
        k = self.k
        self.t[k] = t
        self.x[k] = x
        self.z[k] = z
        self.scalars[k] = (y, r, w, d, out.u, out.u_unsaturated, out.sigma, out.sigma_star, est.d_hat_rate)
        self.k += 1

    def result(self, mode: str, controller: str, n: int, diverged_at: float | None) -> SimulationResult:
        k = self.k
        s = self.scalars[:k]
        return SimulationResult(
            t=self.t[:k],
            x=self.x[:k],
            z=self.z[:k],
            y=s[:, 0],
            r=s[:, 1],
            w=s[:, 2],
            d=s[:, 3],
            u=s[:, 4],
            u_unsaturated=s[:, 5],
            sigma=s[:, 6],
            sigma_star=s[:, 7],
            d_hat_rate=s[:, 8],
            mode=mode,
            controller=controller,
            n=n,
            diverged_at=diverged_at,
        )


def _diverged(*arrays: np.ndarray) -> bool:
    for a in arrays:
        if a.size and not (np.all(np.isfinite(a)) and np.max(np.abs(a)) < DIVERGENCE_BOUND):
            return True
    return False


def simulate(
    loop: ClosedLoop,
    horizon: float,
    dt: float = 1e-3,
    mode: str = "continuous",
    plant_substeps: int = 1,
    engine: str = "auto",
) -> SimulationResult:
    """Simulate ``loop`` over [0, ``horizon``] with step (or sample period) ``dt``.

    Parameters
    ----------
    mode
        ``continuous`` or ``sampled`` (see the module docstring).
    plant_substeps
        RK4 steps of the plant per sample period in ``sampled`` mode.
    engine
        How ``continuous`` mode computes its RK4 steps; all give the same classical RK4 to
        round-off. ``generic`` evaluates plant, observer and controller at every stage (the
        reference); ``affine`` uses the controller's :class:`~.controllers.AffineLaw` to take
        each step as one matrix-vector product plus scalar stage evaluations
        (:mod:`.affine_rk4`, about 20 times faster on the shipped scenarios) and raises
        ``ConfigurationError`` when the loop is not of that form; ``auto`` picks ``affine``
        when applicable, else ``generic``.
        Ignored (``affine`` refused) in ``sampled`` mode.

    Returns
    -------
    SimulationResult
        Samples at t_k = k dt, k = 0..round(horizon / dt); on divergence the run stops and
        ``diverged_at`` holds the time of the first sample that left the finite range.
    """
    if mode not in SIMULATION_MODES:
        raise ConfigurationError(f"mode: unknown {mode!r} (known: {', '.join(SIMULATION_MODES)})")
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigurationError(f"step: must be positive and finite, got {dt}")
    if not (np.isfinite(horizon) and horizon > 0):
        raise ConfigurationError(f"horizon: must be positive and finite, got {horizon}")
    if int(plant_substeps) < 1:
        raise ConfigurationError(f"plant_substeps: must be >= 1, got {plant_substeps}")
    if engine not in SIMULATION_ENGINES:
        raise ConfigurationError(f"engine: unknown {engine!r} (known: {', '.join(SIMULATION_ENGINES)})")
    if engine == "affine" and mode != "continuous":
        raise ConfigurationError(f"engine: 'affine' applies to continuous mode only, not {mode!r}")
    steps = round(horizon / dt)
    plant, observer, controller = loop.plant, loop.observer, loop.controller
    n, nz = plant.n, observer.n
    x, z = loop.initial_states()
    rec = _Recorder(steps + 1, n, nz)
    diverged_at: float | None = None
    C = plant.C[0]

    if mode == "continuous":
        zeta = controller.reset(0.0, observer.estimate(z, plant.output(x)), loop.setpoint(0.0))
        nzeta = len(zeta)
        if engine == "affine" or (engine == "auto" and affine_engine_problem(loop) is None):
            traj = simulate_affine(loop, steps, dt, np.concatenate([x, z, zeta]), DIVERGENCE_BOUND)
            recorded = {f.name: getattr(traj, f.name) for f in fields(traj)}
            return SimulationResult(**recorded, mode=mode, controller=controller.name, n=n)

        def evaluate(t: float, X: np.ndarray) -> tuple[np.ndarray, ControlOutput, Estimate, float]:
            xs, zs, zetas = X[:n], X[n : n + nz], X[n + nz :]
            y = float(C @ xs)
            est = observer.estimate(zs, y)
            out = controller.output(t, zetas, est, loop.setpoint(t))
            dX = np.empty(n + nz + nzeta)
            dX[:n] = plant.derivative(xs, out.u, loop.disturbance(t))
            dX[n : n + nz] = observer.derivative(zs, out.u, y)
            dX[n + nz :] = controller.derivative(zetas, est)
            return dX, out, est, y

        def f(t: float, X: np.ndarray) -> np.ndarray:
            return evaluate(t, X)[0]

        X = np.concatenate([x, z, zeta])
        # Past a divergence (e.g. exp(x1) beyond the float range, long before the bound) a step
        # yields inf or nan; that is silent here and the check at the next sample stops the run.
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(steps + 1):
                t = sample_time(k, dt)
                if _diverged(X):
                    diverged_at = t
                    break
                k1, out, est, y = evaluate(t, X)
                w = loop.disturbance(t)
                xs = X[:n]
                rec.add(t, xs, X[n : n + nz], y, loop.setpoint(t), w, plant.disturbance(xs, w), out, est)
                if k == steps:
                    break
                h = dt
                k2 = f(t + 0.5 * h, X + 0.5 * h * k1)
                k3 = f(t + 0.5 * h, X + 0.5 * h * k2)
                k4 = f(t + h, X + h * k3)
                X = X + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    else:
        sampled_plant = SampledPlant(plant, x, plant_substeps)
        sampled_observer = SampledObserver(observer, loop.x_hat0, dt)
        sampled_controller = SampledController(controller, dt)
        u = 0.0
        for k in range(steps + 1):
            t = sample_time(k, dt)
            x = sampled_plant.x
            if _diverged(x, sampled_observer.z if sampled_observer.started else x):
                diverged_at = t
                break
            y = sampled_plant.output()
            est = sampled_observer.update(y, u)
            r, w = loop.setpoint(t), loop.disturbance(t)
            out = sampled_controller.update(t, est, r)
            assert sampled_observer.z is not None
            rec.add(t, x, sampled_observer.z, y, r, w, sampled_plant.disturbance(w), out, est)
            if k == steps:
                break
            u = out.u
            sampled_plant.step(u, w, dt)
    return rec.result(mode, controller.name, n, diverged_at)
