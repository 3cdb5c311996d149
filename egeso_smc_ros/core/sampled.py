"""Sampled-data building blocks: what each ROS node runs, one sample at a time.

The sampled mode of :func:`~.simulation.simulate` is built from these three classes, and the
plant simulator, observer and controller nodes each hold one of them, so a lockstep run over
ROS computes exactly the same numbers as the core.

Sample k happens at t_k = :func:`sample_time` (k, dt). Over [t_k, t_k+1) the plant input u_k and
the external disturbance w_k are held (zero-order hold).
"""

from __future__ import annotations

import numpy as np

from .controllers import Controller, ControlOutput
from .errors import ConfigurationError
from .integrators import rk4_step
from .observer import Estimate, ExtendedStateObserver
from .plant import LinearPlant

NANOSECONDS = 1_000_000_000
#: How a loop runs: ``lockstep`` (the simulator owns sim time and waits for each command) or
#: ``realtime`` (wall-clock periods).
TIMING_MODES = ("lockstep", "realtime")
LOCKSTEP, REALTIME = TIMING_MODES


def period_ns(dt: float) -> int:
    """A sample period in integer nanoseconds (the resolution of a ROS stamp)."""
    ns = round(dt * NANOSECONDS)
    if ns <= 0:
        raise ConfigurationError(f"sample period: must be at least 1 ns, got {dt}")
    return ns


def sample_time(k: int, dt: float) -> float:
    """t_k in seconds, computed from integer nanoseconds as a ROS stamp converts back.

    Both the core and the nodes get times through :func:`stamp_seconds`, so a profile switching
    at t = 11 s switches at the same sample in both.
    """
    return stamp_seconds(k * period_ns(dt))


def stamp_seconds(nanoseconds: int) -> float:
    """Seconds from integer nanoseconds (a ROS stamp is sec * 1e9 + nanosec)."""
    return nanoseconds / NANOSECONDS


def elapsed_since(previous_ns: int | None, ns: int, nominal_ns: int) -> float | None:
    """Seconds from sample ``previous_ns`` to ``ns`` where that is not the nominal period (a late
    or missed sample in real time), else None (the blocks then step over their own period)."""
    if previous_ns is None or ns - previous_ns == nominal_ns:
        return None
    return stamp_seconds(ns - previous_ns)


class SampledPlant:
    """The plant integrated by RK4 with input and external disturbance held over a period.

    Where the lumped disturbance has no internal term (d = w), eq. 1 with u and w held is linear,
    x' = A x + b with b = Bu u + Bf w constant, and one classical RK4 step of length h is the
    polynomial x+ = M x + N b, M = sum_(j<=4) (hA)^j / j!, N = h sum_(j<=3) (hA)^j / (j+1)!
    (:func:`rk4_linear_matrices`). The plant then steps by one matrix product from matrices
    computed once per step length (the stage-wise RK4 cost ~20 us a sample, a third of the core's
    sampled loop); both are the same RK4, equal to rounding. A plant with an internal term, or a
    subclass that overrides the model, keeps the stage-wise step.
    """

    def __init__(self, plant: LinearPlant, x0: np.ndarray, substeps: int = 1) -> None:
        if int(substeps) < 1:
            raise ConfigurationError(f"plant_substeps: must be >= 1, got {substeps}")
        self.plant = plant
        self.x = np.asarray(x0, dtype=float).reshape(plant.n).copy()
        self.substeps = int(substeps)
        self.linear = plant.internal.function == "none" and all(
            getattr(type(plant), m) is getattr(LinearPlant, m) for m in ("derivative", "disturbance")
        )
        self._steps: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # by dt

    def linear_step(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, N Bu, N Bf) of a whole sample period ``dt`` (its substeps composed)."""
        step = self._steps.get(dt)
        if step is None:
            step = self._steps[dt] = rk4_period(self.plant, dt, self.substeps)
        return step

    def output(self) -> float:
        """The measured output y = C x."""
        return self.plant.output(self.x)

    def disturbance(self, w: float) -> float:
        """The true lumped disturbance d(x, w) at the current state."""
        return self.plant.disturbance(self.x, w)

    def step(self, u: float, w: float, dt: float) -> np.ndarray:
        """Advance one sample period with u and w held; returns the new state."""
        if self.linear:
            M, nu, nf = self.linear_step(dt)
            self.x = x = M @ self.x + nu * u + nf * w
            return x
        plant = self.plant

        def f(_t: float, x: np.ndarray) -> np.ndarray:
            return plant.derivative(x, u, w)

        h = dt / self.substeps
        x = self.x
        for _ in range(self.substeps):
            x = rk4_step(f, 0.0, x, h)
        self.x = x
        return x


def rk4_linear_matrices(A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, N) of one classical RK4 step of x' = A x + b, b constant: x+ = M x + N b.

    The stages k1 = A x + b, k2 = A (x + h/2 k1) + b, k3 = A (x + h/2 k2) + b, k4 = A (x + h k3) + b
    combined as x + h/6 (k1 + 2 k2 + 2 k3 + k4) give M = I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24
    and N = h (I + hA/2 + (hA)^2/6 + (hA)^3/24): the Taylor polynomials of exp(hA) and of
    integral_0^h exp(sA) ds, each to fourth order in h.
    """
    n = A.shape[0]
    hA = h * A
    eye = np.eye(n)
    hA2 = hA @ hA
    hA3 = hA2 @ hA
    M = eye + hA + hA2 / 2.0 + hA3 / 6.0 + (hA3 @ hA) / 24.0
    N = h * (eye + hA / 2.0 + hA2 / 6.0 + hA3 / 24.0)
    return M, N


def rk4_period(plant: LinearPlant, dt: float, substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, n_u, n_f) of one sample period of ``substeps`` RK4 steps of eq. 1 with d = w and u, w
    held: x_(k+1) = M x_k + n_u u_k + n_f w_k (the batch engine takes the same numbers)."""
    M, N = rk4_linear_matrices(plant.A, dt / substeps)
    nu, nf = N @ plant.Bu[:, 0], N @ plant.Bf[:, 0]
    Mk, nuk, nfk = M, nu, nf
    for _ in range(substeps - 1):  # x+ = M (M x + n) + n, substep by substep
        Mk, nuk, nfk = M @ Mk, M @ nuk + nu, M @ nfk + nf
    return Mk, nuk, nfk


class SampledObserver:
    """The extended state observer stepped exactly (ZOH) between samples.

    At sample k it takes the measurement y_k and the input u_(k-1) that was applied over the
    previous period, propagates x_g from sample k-1 (y held at y_(k-1), or ramped to y_k with
    the observer's first-order hold) and returns the estimate at k.
    """

    def __init__(self, observer: ExtendedStateObserver, x_hat0: object | None, dt: float) -> None:
        self.observer = observer
        self.x_hat0 = x_hat0
        self.dt = dt
        self.z: np.ndarray | None = None
        self._y_prev = 0.0

    @property
    def started(self) -> bool:
        return self.z is not None

    def precompute(self, max_periods: int = 10) -> None:
        """Compute the exact steps over 1 to ``max_periods`` periods ahead (one matrix
        exponential each), so that the first sample and the first late ones of a real-time run
        cost no computation (an exponential took ~10 ms at the first sample, 10 periods at 1 kHz).
        """
        dt_ns = period_ns(self.dt)
        for periods in range(1, max_periods + 1):
            gap = elapsed_since(0, periods * dt_ns, dt_ns)
            self.observer.discretize(self.dt if gap is None else gap)

    def update(self, y: float, u_prev: float, elapsed: float | None = None) -> Estimate:
        """Estimate at this sample from y_k and u_(k-1) (ignored at the first sample).

        ``elapsed`` is the time since the previous sample when it is not the nominal period
        (a late or missed sample in real time); the step is exact for it too.
        """
        if self.z is None:
            self.z = self.observer.initial_state(self.x_hat0, y)
        else:
            dt = self.dt if elapsed is None else elapsed
            self.z = self.observer.step(self.z, u_prev, self._y_prev, dt, y_next=y)
        self._y_prev = y
        return self.observer.estimate(self.z, y)


class SampledController:
    """A controller evaluated at the sample instants; its own dynamics stepped exactly (ZOH)."""

    def __init__(self, controller: Controller, dt: float) -> None:
        self.controller = controller
        self.dt = dt
        self.state: np.ndarray | None = None
        self._held: Estimate | None = None

    def update(self, t: float, est: Estimate, r: float, elapsed: float | None = None) -> ControlOutput:
        """u_k for the estimate and set point at t_k; the first call starts the controller.

        The controller's own state is carried from the previous sample over ``elapsed`` (default:
        the nominal period) with the previous estimate held, then the law is evaluated.
        """
        if self.state is None:
            self.state = self.controller.reset(t, est, r)
        else:
            assert self._held is not None
            self.state = self.controller.step(self.state, self._held, self.dt if elapsed is None else elapsed)
        self._held = est
        return self.controller.output(t, self.state, est, r)

    def replace(self, controller: Controller) -> None:
        """Swap in a re-tuned controller mid-run, keeping the run's start (t0, sigma(0))."""
        if self.state is not None:
            controller.continue_from(self.controller)
            if len(self.state) != controller.state_dim:
                self.state = np.zeros(controller.state_dim)
        self.controller = controller


class LockstepInputs:
    """The inputs one lockstep sample waits for: the command answering it and, when the
    disturbance comes from outside, w for it.

    The simulator holds sample k (stamp :attr:`sample_ns`) until both are in (:meth:`take`), so a
    run is deterministic whatever the delivery order. A command for any other stamp, or a second
    one for this stamp, is stale or a duplicate (a re-sent sample answered twice) and refused;
    w for this or a later sample is kept (it may come ahead of the command), older w is dropped.
    """

    def __init__(self, needs_disturbance: bool) -> None:
        self.needs_disturbance = needs_disturbance
        self.sample_ns = 0
        self._command: float | None = None
        self._disturbance: dict[int, float] = {}

    def expect(self, sample_ns: int) -> None:
        """Sample ``sample_ns`` is published: wait for its inputs (a re-sent sample keeps them)."""
        if sample_ns != self.sample_ns:
            self.sample_ns = sample_ns
            self._command = None

    def offer_command(self, stamp_ns: int, u: float) -> bool:
        """Accept ``u`` if it answers the current sample and is the first answer to it."""
        if stamp_ns != self.sample_ns or self._command is not None:
            return False
        self._command = u
        return True

    def offer_disturbance(self, stamp_ns: int, w: float) -> bool:
        """Keep w for the current or a later sample; False for an older one."""
        if stamp_ns < self.sample_ns:
            return False
        self._disturbance[stamp_ns] = w
        return True

    def waiting_for(self) -> str | None:
        """What the current sample still lacks ("command", "disturbance w"), None when complete."""
        if self._command is None:
            return "command"
        if self.needs_disturbance and self.sample_ns not in self._disturbance:
            return "disturbance w"
        return None

    def take(self) -> tuple[float, float | None] | None:
        """(u, w) of the current sample once both are in (w None when not needed), else None."""
        if self.waiting_for() is not None:
            return None
        u, self._command = self._command, None
        assert u is not None
        w = self._disturbance.pop(self.sample_ns) if self.needs_disturbance else None
        return u, w


class PeriodClock:
    """Real-time periods of length ``dt`` on a wall clock (seconds, e.g. ``time.perf_counter``).

    :meth:`periods` tells how many periods a tick at ``now`` covers: 0 for an early wake-up
    (more than half a period before the next deadline), 1 on time, n > 1 when it comes late, the
    n - 1 periods without a tick counted in :attr:`missed`. The physics integrates all n with
    the command held, so simulated time never falls behind the wall clock.
    """

    def __init__(self, dt: float) -> None:
        if not dt > 0:
            raise ConfigurationError(f"period: must be positive, got {dt}")
        self.dt = dt
        self.next_deadline: float | None = None
        self.missed = 0

    def start(self, now: float) -> None:
        self.next_deadline = now + self.dt

    def periods(self, now: float) -> int:
        if self.next_deadline is None:
            raise RuntimeError("PeriodClock.periods before start")
        if now < self.next_deadline - 0.5 * self.dt:
            return 0
        n = 1 + max(0, int((now - self.next_deadline) / self.dt))
        self.missed += n - 1
        self.next_deadline += n * self.dt
        return n
