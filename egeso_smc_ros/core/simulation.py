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

from collections.abc import Callable

import numpy as np

from .affine_rk4 import affine_engine_problem, simulate_affine
from .closed_loop import ClosedLoop
from .controllers import ControlOutput
from .errors import ConfigurationError
from .observer import Estimate
from .result import SimulationResult
from .sampled import SampledController, SampledObserver, SampledPlant, sample_time
from .sensor import Sensor

SIMULATION_MODES = ("continuous", "sampled")
#: Engines of the continuous mode: ``auto`` (affine when applicable, else generic), ``affine``
#: (RK4 by projections, :mod:`.affine_rk4`) and ``generic`` (the per-stage reference loop).
SIMULATION_ENGINES = ("auto", "affine", "generic")
#: Any state beyond this magnitude counts as divergence (well before float overflow).
DIVERGENCE_BOUND = 1e12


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


def continuous_closed_loop(
    loop: ClosedLoop,
) -> tuple[Callable[[float, np.ndarray], tuple[np.ndarray, ControlOutput, Estimate, float]], np.ndarray]:
    """The continuous-mode closed loop as one ODE over X = [x, x_g, zeta].

    Returns ``evaluate(t, X) -> (X', control output, estimate, y)`` and X(0). Starts the
    controller (latching sigma(0) for reaching-phase elimination), so call it once per run.
    """
    plant, observer, controller = loop.plant, loop.observer, loop.controller
    n, nz = plant.n, observer.n
    x, z = loop.initial_states()
    zeta = controller.reset(0.0, observer.estimate(z, plant.output(x)), loop.setpoint(0.0))
    nzeta = len(zeta)
    C = plant.C[0]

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

    return evaluate, np.concatenate([x, z, zeta])


def check_run_arguments(horizon: float, dt: float, mode: str, plant_substeps: int) -> None:
    """The arguments every run shares (this module's and the batch engine's): one line naming
    the bad one."""
    if mode not in SIMULATION_MODES:
        raise ConfigurationError(f"mode: unknown {mode!r} (known: {', '.join(SIMULATION_MODES)})")
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigurationError(f"step: must be positive and finite, got {dt}")
    if not (np.isfinite(horizon) and horizon > 0):
        raise ConfigurationError(f"horizon: must be positive and finite, got {horizon}")
    if int(plant_substeps) < 1:
        raise ConfigurationError(f"plant_substeps: must be >= 1, got {plant_substeps}")


def simulate(
    loop: ClosedLoop,
    horizon: float,
    dt: float = 1e-3,
    mode: str = "continuous",
    plant_substeps: int = 1,
    engine: str = "auto",
    sensor: Sensor | None = None,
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
    sensor
        ``sampled`` mode: the sensor between plant and observer (:class:`~.sensor.Sensor`:
        quantization, delay); the observer sees its measurement, the result keeps the true y.

    Returns
    -------
    SimulationResult
        Samples at t_k = k dt, k = 0..round(horizon / dt); on divergence the run stops and
        ``diverged_at`` holds the time of the first sample that left the finite range.
    """
    check_run_arguments(horizon, dt, mode, plant_substeps)
    if engine not in SIMULATION_ENGINES:
        raise ConfigurationError(f"engine: unknown {engine!r} (known: {', '.join(SIMULATION_ENGINES)})")
    if engine == "affine" and mode != "continuous":
        raise ConfigurationError(f"engine: 'affine' applies to continuous mode only, not {mode!r}")
    if sensor is not None and mode == "continuous":
        raise ConfigurationError("sensor: applies to sampled mode only (a sensor samples)")
    steps = round(horizon / dt)
    rec = _Recorder(steps + 1, loop.plant.n, loop.observer.n)
    if mode == "continuous":
        evaluate, X0 = continuous_closed_loop(loop)
        if engine == "affine" or (engine == "auto" and affine_engine_problem(loop) is None):
            return simulate_affine(loop, steps, dt, X0, DIVERGENCE_BOUND)
        diverged_at = _generic_rk4(loop, steps, dt, evaluate, X0, rec)
    else:
        diverged_at = _sampled_loop(loop, steps, dt, plant_substeps, sensor, rec)
    return rec.result(mode, loop.controller.name, loop.plant.n, diverged_at)


def _generic_rk4(
    loop: ClosedLoop,
    steps: int,
    dt: float,
    evaluate: Callable[[float, np.ndarray], tuple[np.ndarray, ControlOutput, Estimate, float]],
    X0: np.ndarray,
    rec: _Recorder,
) -> float | None:
    """The continuous mode's per-stage reference loop (``engine="generic"``): classical RK4 of
    :func:`continuous_closed_loop`, every sample into ``rec``; returns the divergence time."""
    plant, n, nz = loop.plant, loop.plant.n, loop.observer.n

    def f(t: float, X: np.ndarray) -> np.ndarray:
        return evaluate(t, X)[0]

    X = X0
    # Past a divergence (e.g. exp(x1) beyond the float range, long before the bound) a step
    # yields inf or nan; that is silent here and the check at the next sample stops the run.
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps + 1):
            t = sample_time(k, dt)
            if _diverged(X):
                return t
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
    return None


def _sampled_loop(
    loop: ClosedLoop, steps: int, dt: float, plant_substeps: int, sensor: Sensor | None, rec: _Recorder
) -> float | None:
    """The sampled mode: the blocks of :mod:`.sampled` (plant with u and w held, the observer's
    and controller's exact steps), every sample into ``rec``; returns the divergence time."""
    sampled_plant = SampledPlant(loop.plant, loop.initial_states()[0], plant_substeps)
    sampled_observer = SampledObserver(loop.observer, loop.x_hat0, dt)
    sampled_controller = SampledController(loop.controller, dt)
    u = 0.0
    for k in range(steps + 1):
        t = sample_time(k, dt)
        x = sampled_plant.x
        if _diverged(x, sampled_observer.z if sampled_observer.started else x):
            return t
        y = sampled_plant.output()
        est = sampled_observer.update(sensor.measure(y) if sensor is not None else y, u)
        r, w = loop.setpoint(t), loop.disturbance(t)
        out = sampled_controller.update(t, est, r)
        assert sampled_observer.z is not None
        rec.add(t, x, sampled_observer.z, y, r, w, sampled_plant.disturbance(w), out, est)
        if k == steps:
            break
        u = out.u
        sampled_plant.step(u, w, dt)
    return None
