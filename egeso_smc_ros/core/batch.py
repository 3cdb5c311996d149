"""Batch engine: N closed loops simulated at once, vectorised over the members.

A batch is N :class:`~.simulation.ClosedLoop` members of one structure (same state dimensions,
same kind of controller, observer and internal disturbance) that share the time grid, the set
point r(t) and the shape of the disturbance w(t). Typical batches:

- one design on N plants (:func:`plant_batch`): the observer and controller designed once on the
  nominal model (eq. 7-8, 5-6, 20-24) run on N perturbed plants (A, Bu, Bf, C of eq. 1 differ);
- N gain sets on one plant (:func:`gain_batch`).

Per member there may also be a disturbance scale (w_i(t) = s_i w(t)), the saturation limits
(taken from each member's controller) and, in sampled mode, an encoder resolution and a
transport delay in whole samples (:class:`~.sensor.Sensor`).

The two modes are those of :func:`~.simulation.simulate`, computed with the same floating-point
operations in the same order, so that each member reproduces its single run:

``continuous``
    Classical RK4 of the stacked state X = [x, z, zeta] by projections (:mod:`.affine_rk4`): per
    step, the four stage evaluations of saturation, switching term and d_int (R2-R4 there) are
    vectorised over the members, and the step (R1) is one batched matrix-vector product
    ``W_i [u_1..u_4, e_1..e_4, X]`` (numpy's stacked ``matmul``, one BLAS gemv per member, the
    call the single run makes). Each member's M, B_u, B_d and rows come from its
    :func:`~.affine_rk4.affine_loop`; the tables W_i are :func:`~.affine_rk4.rk4_tables` taken
    for all members at once (the same RK4 recursion on the stacked M, the same products).
``sampled``
    The sampled-data loop of :mod:`.sampled`: the plant by RK4 with u and w held (eq. 1), the
    encoder (quantization, delay), the exact ZOH observer step (eq. 7 discretised by
    ``ExtendedStateObserver.discretize``) and estimate, the EGESOBC compensator's ZOH step
    (``compensator_zoh``), the law (:class:`~.controllers.AffineLaw`: GESOBC eq. 2-3, EGESOBC
    eq. 5-6, LESOSMC, the proposed eq. 20-24) and the saturation, each vectorised over the
    members with every matrix product a stacked ``matmul`` (one BLAS call per member, as in
    the single run). Sample 0 (observer start, controller reset, sigma(0) of eq. 24) is
    computed by the members' own objects.

The members' trajectories therefore equal :func:`~.simulation.simulate` of each member's loop
(:func:`member_loop`, :func:`member_sensor`) to round-off; on this machine they are identical
to the last bit. A plant's internal disturbance term is evaluated as the single run evaluates it
too: by numpy in sampled mode, by ``math`` per element in continuous mode (a Python call per
member and stage, so such plants run slower).

Divergence is detected per member with :data:`~.simulation.DIVERGENCE_BOUND` as the single run
detects it (continuous: the first sample whose X is non-finite or beyond the bound; sampled: x of
sample k or the observer state of sample k - 1); a diverged member is frozen (its state set to
zero, its indices closed) and reported with the time, the others go on.

Indices are accumulated while the batch runs, block by block (:data:`DEFAULT_BLOCK` samples), so
memory is O(N x block) unless ``keep_trajectories`` asks for the full records. The integrals are
those of :func:`~.metrics.performance_indices`; overshoot and settling time are the
definitions of :func:`~.metrics.overshoot` and :func:`~.metrics.settling_time` taken in
streaming form (a running maximum / minimum of y, the last sample outside the band).
"""

from __future__ import annotations

import copy
import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .affine_rk4 import (
    SCALAR_INTERNAL_TERMS,
    AffineLoop,
    affine_engine_problem,
    affine_loop,
    fill_forcing,
    reaching_function_values,
    rk4_linear_step,
    sample_times,
    stage_constant_values,
    stage_profile,
    stage_row_values,
    trajectory_record,
)
from .compensator import compensator_zoh
from .controllers import EGESOBC, LESOSMC, Controller, _SlidingModeController
from .errors import ConfigurationError
from .metrics import INDEX_NAMES, SETTLED_HOLD_FRACTION, settling_time
from .plant import INTERNAL_TERMS, LinearPlant
from .profiles import Profile
from .result import SimulationResult
from .sensor import Sensor
from .simulation import (
    DIVERGENCE_BOUND,
    ClosedLoop,
    check_run_arguments,
    continuous_closed_loop,
)

if TYPE_CHECKING:
    from .scenario import Scenario

#: Samples per block: indices and divergence are processed once a block, vectorised over it.
DEFAULT_BLOCK = 128
#: Names of :attr:`BatchResult.indices`: the five of :mod:`.metrics`, then the step-response
#: figures of :meth:`~.result.SimulationResult.summary` and the peaks.
BATCH_INDEX_NAMES = (
    *INDEX_NAMES,
    "overshoot_percent",
    "settling_time_s",
    "peak_abs_alpha",
    "peak_abs_u",
)
#: The settling band of :func:`~.metrics.settling_time` (its default).
SETTLING_BAND: float = inspect.signature(settling_time).parameters["band"].default


@dataclass(frozen=True)
class ScaledProfile:
    """The profile ``scale * profile(t)``: member i's disturbance w_i(t) = s_i w(t)."""

    profile: Profile
    scale: float

    def __call__(self, t: float) -> float:
        return self.scale * self.profile(t)


@dataclass
class BatchResult:
    """Per-member indices of a batch run (and, on request, the full records).

    Attributes
    ----------
    mode
        ``continuous`` or ``sampled``.
    controllers
        Each member's controller name.
    t
        The sample grid t_k = k dt, k = 0..steps (common to all members).
    indices
        :data:`BATCH_INDEX_NAMES` -> array (N,). IAE, ISE, ITAE, ITSE and control ITAE exactly
        as :func:`~.metrics.performance_indices` defines them (trapezoid on the sample grid,
        over the samples the member recorded); overshoot [%] and 2 % settling time [s] as
        :func:`~.metrics.overshoot` and :func:`~.metrics.settling_time` over t < transient_end
        (NaN for a diverged member); peak |alpha| (the deflection state, NaN without one) and
        peak |u| of the applied input over the recorded samples.
    diverged, diverged_at
        Per member: whether it left the finite range, and the time of the first sample that
        did (NaN when it did not); the single run's ``diverged_at``.
    settled
        Per member: :func:`~.metrics.settled` of its run (in the band throughout the final part
        of the window t < transient_end and at the end), so that a limit cycle is not settled.
    trajectories
        With ``keep_trajectories``: one :class:`~.result.SimulationResult` per member, as
        :func:`~.simulation.simulate` records it; else ``None``.
    """

    mode: str
    controllers: tuple[str, ...]
    t: np.ndarray
    indices: dict[str, np.ndarray]
    diverged: np.ndarray
    diverged_at: np.ndarray
    settled: np.ndarray
    trajectories: list[SimulationResult] | None = None

    @property
    def size(self) -> int:
        """Number of members N."""
        return len(self.diverged)

    def member(self, i: int) -> dict[str, float]:
        """Member ``i``'s indices as one dict (keys :data:`BATCH_INDEX_NAMES`)."""
        return {name: float(values[i]) for name, values in self.indices.items()}


# --- building batches ----------------------------------------------------------------------


def plant_batch(loop: ClosedLoop, plants: Sequence[LinearPlant]) -> list[ClosedLoop]:
    """One design on N plants: ``loop``'s observer and controller (designed once, on the
    nominal model) closed around each plant of ``plants``.

    Each member gets its own shallow copy of the controller (its run state: t0, sigma(0)); the
    observer and the gains are shared. Set point, disturbance and initial states are ``loop``'s.
    """
    return [
        ClosedLoop(
            plant=p,
            observer=loop.observer,
            controller=copy.copy(loop.controller),
            setpoint=loop.setpoint,
            disturbance=loop.disturbance,
            x0=loop.x0,
            x_hat0=loop.x_hat0,
        )
        for p in plants
    ]


def gain_batch(scenario: Scenario, key: str, gains: Sequence[Mapping[str, Any]]) -> list[ClosedLoop]:
    """N gain sets on the scenario's plant: controller ``key`` re-designed for each mapping of
    ``gains`` (``c1``/``c``/``c_d`` go into the surface, ``k_s``, ``alpha``, ``eta``, ... at the
    top level, as :func:`~.scenario.tuned_spec` does). The profiles are built once and shared.
    """
    from .scenario import build_controller, tuned_spec

    base = scenario.build_loop(key)
    spec = scenario.controller_spec(key)
    loops = []
    for g in gains:
        observer, controller, x_hat0 = build_controller(
            scenario.plant, scenario.saturation, tuned_spec(spec, g)
        )
        loops.append(
            ClosedLoop(
                plant=scenario.plant,
                observer=observer,
                controller=controller,
                setpoint=base.setpoint,
                disturbance=base.disturbance,
                x0=base.x0,
                x_hat0=x_hat0,
            )
        )
    return loops


def member_loop(loop: ClosedLoop, disturbance_scale: float | None = None) -> ClosedLoop:
    """The single loop that member ``loop`` of a batch with this disturbance scale is: the
    same loop with w(t) replaced by ``disturbance_scale * w(t)`` (:class:`ScaledProfile`)."""
    if disturbance_scale is None:
        return loop
    return ClosedLoop(
        plant=loop.plant,
        observer=loop.observer,
        controller=loop.controller,
        setpoint=loop.setpoint,
        disturbance=ScaledProfile(loop.disturbance, float(disturbance_scale)),
        x0=loop.x0,
        x_hat0=loop.x_hat0,
    )


def member_sensor(counts_per_rev: int = 0, delay_samples: int = 0) -> Sensor | None:
    """The :class:`~.sensor.Sensor` of one sampled-mode member (``None`` when exact)."""
    if not counts_per_rev and not delay_samples:
        return None
    return Sensor(counts_per_rev=int(counts_per_rev), delay_samples=int(delay_samples))


# --- helpers ----------------------------------------------------------------------------------


def _per_member(value: object, size: int, name: str, default: float, integer: bool = False) -> np.ndarray:
    """``value`` as an array (size,): ``None`` gives ``default``, a scalar is broadcast."""
    if value is None:
        return np.full(size, default, dtype=np.int64 if integer else float)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ConfigurationError(f"{name}: expected {size} values (one per member), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name}: contains non-finite entries")
    if integer:
        if np.any(arr < 0) or np.any(arr != np.round(arr)):
            raise ConfigurationError(f"{name}: expected whole numbers >= 0")
        return arr.astype(np.int64)
    return arr


def _bdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products a_i . b_i, (N, m) x (N, m) -> (N,): one BLAS ddot per row, the
    call ``float(a_i @ b_i)`` makes for two vectors."""
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


def _bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Row-wise matrix-vector products A_i x_i, (N, p, m) x (N, m) -> (N, p): one BLAS gemv per
    member, the call ``A_i @ x_i`` makes."""
    return np.matmul(A, x[:, :, None])[:, :, 0]


def _unit_row(rows: np.ndarray) -> int | None:
    """j when every row is the unit row e_j (the output is one state), else ``None``.

    Then c . x = x_j exactly for finite x, in any summation order and with or without fused
    multiply-adds (the other products are exact zeros), so it is read instead of computed."""
    first = rows[0]
    if not np.all(rows == first) or np.count_nonzero(first) != 1:
        return None
    j = int(np.flatnonzero(first)[0])
    return j if first[j] == 1.0 else None


def _scalar_term(function: str) -> Callable[[float], float]:
    """d_int's f (gain 1) as a float function, as :func:`~.affine_rk4.scalar_internal_term`
    evaluates it (``math``; overflow inf, domain error nan), else the plant's own term."""
    fn = SCALAR_INTERNAL_TERMS.get(function)
    if fn is None:
        term = INTERNAL_TERMS[function]

        def vector_term(v: float) -> float:
            return term(np.array([v]), 0)

        return vector_term
    scalar = fn

    def f(v: float) -> float:
        try:
            return scalar(v)
        except OverflowError:
            return math.inf
        except ValueError:
            return math.nan

    return f


def _internal_math(function: str, gain: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Per-member d_int = gain_i f(v_i) with f in ``math`` (continuous mode, as the affine engine)."""
    f = _scalar_term(function)

    def d_int(v: np.ndarray) -> np.ndarray:
        return gain * np.fromiter(map(f, v.tolist()), dtype=float, count=len(v))

    return d_int


def _internal_numpy(function: str, gain: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Per-member d_int = gain_i f(v_i) with numpy's f (sampled mode, as ``plant.derivative``)."""
    ufuncs: dict[str, Callable[[np.ndarray], np.ndarray]] = {"exp": np.exp, "tanh": np.tanh, "sin": np.sin}
    fn = ufuncs.get(function)
    if fn is None:
        term = INTERNAL_TERMS[function]

        def d_int(v: np.ndarray) -> np.ndarray:
            return gain * np.array([term(np.array([a]), 0) for a in v.tolist()])

        return d_int
    ufunc = fn

    def d_int_ufunc(v: np.ndarray) -> np.ndarray:
        return gain * ufunc(v)

    return d_int_ufunc


def _reaching(controllers: Sequence[Controller]) -> Callable[[np.ndarray], np.ndarray]:
    """The members' switching function s(sigma), vectorised: LESOSMC ``sign`` or ``sat``."""
    kinds = set()
    for c in controllers:
        overridden = "reaching_term" in vars(c) or type(c).reaching_term is not LESOSMC.reaching_term
        if not isinstance(c, LESOSMC) or overridden:
            raise ConfigurationError(
                f"batch: controller {c.name!r} switches with a reaching term the batch engine cannot "
                "vectorise (only LESOSMC sign/sat)"
            )
        kinds.add(c.switching)
    if len(kinds) != 1:
        raise ConfigurationError(f"batch: members switch with different functions {sorted(kinds)}")
    if kinds == {"sign"}:
        return np.sign
    width = np.array([c.boundary_layer for c in controllers])  # type: ignore[attr-defined]

    def sat(s: np.ndarray) -> np.ndarray:
        return np.clip(s / width, -1.0, 1.0)

    return sat


def _same_profiles(loops: Sequence[ClosedLoop]) -> None:
    first = loops[0]
    for i, loop in enumerate(loops):
        if not (loop.setpoint is first.setpoint or loop.setpoint == first.setpoint):
            raise ConfigurationError(f"batch: member {i} has another set point than member 0")
        if not (loop.disturbance is first.disturbance or loop.disturbance == first.disturbance):
            raise ConfigurationError(
                f"batch: member {i} has another disturbance than member 0 (use disturbance_scale)"
            )


def _deflection_index(plants: Sequence[LinearPlant], state: int | str | None) -> int | None:
    if state is None:
        return None
    if isinstance(state, str):
        names = {p.state_names for p in plants}
        if len(names) != 1:
            raise ConfigurationError("batch: members name their states differently")
        (names_0,) = names
        return names_0.index(state) if state in names_0 else None
    n = plants[0].n
    if not 0 <= int(state) < n:
        raise ConfigurationError(f"deflection_state: index {state} outside 0..{n - 1}")
    return int(state)


# --- streaming indices ----------------------------------------------------------------------


class _Indices:
    """The batch's indices, accumulated block by block from the recorded samples.

    The trapezoid sum_k d_k (f_k + f_(k+1)) / 2 of :func:`~.metrics.performance_indices` is
    taken as the weighted sum sum_k c_k f_k with c_k = (d_(k-1) + d_k) / 2 (the same integral,
    rounded differently: a few ulp of the result), one matrix-vector product per block; the t
    factor of ITAE, ITSE and control ITAE goes into the weights.
    """

    def __init__(self, size: int, t: np.ndarray, r: np.ndarray, transient_end: float | None) -> None:
        self.size = size
        self.t = t
        self.r = r
        tau = t - t[0]
        d = np.diff(t)
        self.c = np.zeros(len(t))  # trapezoid weights on the full run
        self.c[:-1] += d / 2.0
        self.c[1:] += d / 2.0
        self.ct = self.c * tau
        self.d = d
        self.sums = np.zeros((5, size))
        self.count = np.zeros(size, dtype=np.int64)  # samples recorded per member
        self.peak_u = np.full(size, -np.inf)
        self.peak_alpha = np.full(size, -np.inf)
        # Overshoot and settling time over t < transient_end (as SimulationResult.summary).
        in_window = t < transient_end if transient_end is not None else np.ones(len(t), bool)
        self.window_end = int(np.count_nonzero(in_window))  # window = samples 0..window_end-1
        if self.window_end and not np.all(in_window[: self.window_end]):
            raise ConfigurationError("transient_end: the window must be a prefix of the grid")
        self.r_final = float(r[self.window_end - 1]) if self.window_end else math.nan
        self.sign = np.zeros(size)
        self.size_abs = np.zeros(size)
        self.regulation = np.zeros(size, dtype=bool)
        self.y_max = np.full(size, -np.inf)
        self.y_min = np.full(size, np.inf)
        self.max_err = np.zeros(size)
        self.last_outside = np.full(size, -1, dtype=np.int64)
        self.end_error = np.full(size, math.nan)  # |y - r| at the run's last sample

    def add(
        self,
        k0: int,
        y: np.ndarray,
        u: np.ndarray,
        alpha: np.ndarray | None,
        first_bad: np.ndarray,
    ) -> None:
        """Samples k0..k0+b-1, signals (b, N); a member records sample k while k < first_bad
        (its first diverged sample)."""
        b = len(y)
        sl = slice(k0, k0 + b)
        e = y - self.r[sl, None]
        ae = np.abs(e)
        e2 = e * e
        au = np.abs(u)
        complete = bool(np.all(first_bad > k0 + b))  # no member records its last sample here
        valid = None if complete else (k0 + np.arange(b))[:, None] < first_bad[None, :]
        c, ct = self.c[sl], self.ct[sl]
        if not complete:
            # A member's last recorded sample closes its integral: weight d_(k-1) / 2 only.
            last = first_bad - 1
            c = np.where(valid, c[:, None], 0.0)
            ct = np.where(valid, ct[:, None], 0.0)
            ends = (last >= k0) & (last < k0 + b) & (last < len(self.t) - 1)
            for i in np.flatnonzero(ends):
                j = last[i]
                cj = self.d[j - 1] / 2.0 if j > 0 else 0.0
                c[j - k0, i] = cj
                ct[j - k0, i] = cj * (self.t[j] - self.t[0])
            with np.errstate(invalid="ignore"):
                ae, e2, au = (np.where(valid, a, 0.0) for a in (ae, e2, au))
            self.sums[0] += np.einsum("bi,bi->i", c, ae)
            self.sums[1] += np.einsum("bi,bi->i", c, e2)
            self.sums[2] += np.einsum("bi,bi->i", ct, ae)
            self.sums[3] += np.einsum("bi,bi->i", ct, e2)
            self.sums[4] += np.einsum("bi,bi->i", ct, au)
        else:
            self.sums[0] += c @ ae
            self.sums[1] += c @ e2
            self.sums[2] += ct @ ae
            self.sums[3] += ct @ e2
            self.sums[4] += ct @ au
        self.count += b if complete else valid.sum(axis=0)
        self.peak_u = np.maximum(self.peak_u, au.max(axis=0))
        if alpha is not None:
            aa = np.abs(alpha)
            if not complete:
                with np.errstate(invalid="ignore"):
                    aa = np.where(valid, aa, 0.0)
            self.peak_alpha = np.maximum(self.peak_alpha, aa.max(axis=0))
        if k0 == 0:  # the step's direction and size, from y0
            size = self.r_final - y[0]
            self.sign = np.sign(size)
            self.size_abs = np.abs(size)
            self.regulation = ~(self.size_abs > 1e-12)
        if k0 + b == len(self.t):  # the block holds the run's last sample
            self.end_error = np.abs(e[-1])
        w = min(b, max(0, self.window_end - k0))  # samples of this block in the window
        if w:
            yw = y[:w]
            vw = None if complete else valid[:w]
            if vw is not None:
                with np.errstate(invalid="ignore"):
                    self.y_max = np.maximum(self.y_max, np.where(vw, yw, -np.inf).max(axis=0))
                    self.y_min = np.minimum(self.y_min, np.where(vw, yw, np.inf).min(axis=0))
            else:
                self.y_max = np.maximum(self.y_max, yw.max(axis=0))
                self.y_min = np.minimum(self.y_min, yw.min(axis=0))
            err = np.abs(yw - self.r_final)
            if vw is not None:
                with np.errstate(invalid="ignore"):
                    err = np.where(vw, err, 0.0)
            if self.regulation.any():
                # A regulation run's band is relative to max |y - r_final|; with the running
                # maximum the last sample outside it is the same (every later maximum is outside).
                running = np.maximum.accumulate(np.maximum(err, self.max_err[None, :]), axis=0)
                self.max_err = running[-1]
                scale = np.where(self.regulation[None, :], running, self.size_abs[None, :])
            else:
                scale = self.size_abs[None, :]
            outside = err > SETTLING_BAND * scale
            hit = outside.any(axis=0)
            last_in_block = k0 + w - 1 - np.argmax(outside[::-1], axis=0)
            self.last_outside = np.where(hit, np.maximum(self.last_outside, last_in_block), self.last_outside)

    def result(self, diverged: np.ndarray) -> dict[str, np.ndarray]:
        t = self.t
        empty = self.count == 0
        out: dict[str, np.ndarray] = {}
        for j, name in enumerate(INDEX_NAMES):
            out[name] = np.where(empty, math.nan, np.where(self.count == 1, 0.0, self.sums[j]))
        # overshoot: max((y - r_final) sign) = sign (max or min y - r_final), exactly.
        excess = np.where(self.sign > 0, self.y_max - self.r_final, -(self.y_min - self.r_final))
        with np.errstate(invalid="ignore", divide="ignore"):
            over = np.maximum(0.0, excess) / self.size_abs * 100.0
        over = np.where(self.size_abs < 1e-12, math.nan, over)
        t_first = float(t[0])
        last = self.last_outside
        settle = np.where(last < 0, t_first, t[np.minimum(last + 1, len(t) - 1)] - t_first)
        settle = np.where(last == self.window_end - 1, math.nan, settle)
        bad = diverged | empty | (self.window_end == 0)
        out["overshoot_percent"] = np.where(bad, math.nan, over)
        out["settling_time_s"] = np.where(bad, math.nan, settle)

        out["peak_abs_alpha"] = np.where(empty | ~np.isfinite(self.peak_alpha), math.nan, self.peak_alpha)
        out["peak_abs_u"] = np.where(empty, math.nan, self.peak_u)
        return out

    def settled(self, diverged: np.ndarray) -> np.ndarray:
        """:func:`~.metrics.settled` per member: in the band over the window's last hold
        samples (the last outside sample before them) and at the run's last sample."""
        hold = max(1, round(SETTLED_HOLD_FRACTION * self.window_end))
        scale = np.where(self.regulation, self.max_err, self.size_abs)
        with np.errstate(invalid="ignore"):
            at_end = self.end_error <= SETTLING_BAND * scale
        ok = ~diverged & (self.count > 0) & (self.window_end > 0)
        return ok & (self.last_outside < self.window_end - hold) & at_end


# --- the engine -------------------------------------------------------------------------------


def simulate_batch(
    loops: Sequence[ClosedLoop],
    horizon: float,
    dt: float = 1e-3,
    mode: str = "continuous",
    *,
    disturbance_scale: Sequence[float] | np.ndarray | None = None,
    counts_per_rev: Sequence[int] | np.ndarray | None = None,
    delay_samples: Sequence[int] | np.ndarray | None = None,
    plant_substeps: int = 1,
    transient_end: float | None = None,
    deflection_state: int | str | None = "alpha",
    keep_trajectories: bool = False,
    block: int = DEFAULT_BLOCK,
) -> BatchResult:
    """Simulate the N closed loops ``loops`` over [0, ``horizon``] with step ``dt``, at once.

    Parameters
    ----------
    loops
        The members (:func:`plant_batch`, :func:`gain_batch`, or any loops of one structure
        with the same set point and disturbance profiles). Each member's controller is copied
        before it is started, so the loops are left as they are.
    horizon, dt, mode, plant_substeps
        As :func:`~.simulation.simulate` (``engine`` is always the affine one in continuous mode).
    disturbance_scale
        (N,) factors s_i of the disturbance, w_i(t) = s_i w(t) (default 1).
    counts_per_rev, delay_samples
        Sampled mode only: (N,) encoder counts per revolution of y (0 = exact) and transport
        delay in whole samples (:class:`~.sensor.Sensor`; default exact, no delay).
    transient_end
        Overshoot and settling time are taken over t < transient_end (default: the whole run).
    deflection_state
        The state whose peak |.| is reported as ``peak_abs_alpha``: a state name (default
        ``alpha``, the SLFM's deflection; NaN for a plant without it), an index, or ``None``.
    keep_trajectories
        Also return every member's full record (O(N x steps) memory; for tests and figures).
    block
        Samples per block of index accumulation and divergence checks.

    Returns
    -------
    BatchResult
        Per-member indices, divergence flags and times, and optionally the records. Member i
        equals ``simulate(member_loop(loops[i], s_i), horizon, dt, mode,
        sensor=member_sensor(c_i, d_i))`` to round-off.
    """
    check_run_arguments(horizon, dt, mode, plant_substeps)
    if int(block) < 1:
        raise ConfigurationError(f"block: must be >= 1, got {block}")
    loops = list(loops)
    if not loops:
        raise ConfigurationError("batch: no members")
    size = len(loops)
    scale = _per_member(disturbance_scale, size, "disturbance_scale", 1.0)
    if mode == "continuous" and (counts_per_rev is not None or delay_samples is not None):
        raise ConfigurationError(
            "counts_per_rev, delay_samples: apply to sampled mode only (a sensor samples)"
        )
    counts = _per_member(counts_per_rev, size, "counts_per_rev", 0, integer=True)
    delays = _per_member(delay_samples, size, "delay_samples", 0, integer=True)
    _same_profiles(loops)
    for i, loop in enumerate(loops):
        problem = affine_engine_problem(loop)
        if problem is not None:
            raise ConfigurationError(f"batch: member {i}: {problem}")
    # Own copies of the controllers: starting them (t0, sigma(0)) must not touch the caller's.
    loops = [
        ClosedLoop(
            lp.plant, lp.observer, copy.copy(lp.controller), lp.setpoint, lp.disturbance, lp.x0, lp.x_hat0
        )
        for lp in loops
    ]
    steps = round(horizon / dt)
    t = sample_times(steps, dt)
    r = np.array([loops[0].setpoint(v) for v in t.tolist()], dtype=float)
    acc = _Indices(size, t, r, transient_end)
    alpha_index = _deflection_index([lp.plant for lp in loops], deflection_state)
    if mode == "continuous":
        first_bad, trajectories = _run_continuous(
            loops, steps, dt, t, scale, acc, alpha_index, keep_trajectories, int(block)
        )
    else:
        first_bad, trajectories = _run_sampled(
            loops, steps, dt, t, r, scale, counts, delays, int(plant_substeps), acc, alpha_index,
            keep_trajectories, int(block),
        )  # fmt: skip
    diverged = first_bad <= steps
    diverged_at = np.where(diverged, t[np.minimum(first_bad, steps)], math.nan)
    return BatchResult(
        mode=mode,
        controllers=tuple(lp.controller.name for lp in loops),
        t=t,
        indices=acc.result(diverged),
        diverged=diverged,
        diverged_at=diverged_at,
        settled=acc.settled(diverged),
        trajectories=trajectories,
    )


def _structure_check(values: Sequence[object], what: str) -> None:
    if len(set(values)) != 1:
        raise ConfigurationError(f"batch: the members differ in {what} ({sorted(map(str, set(values)))})")


def _block_constants(
    forcing: np.ndarray, base: tuple[np.ndarray, np.ndarray, np.ndarray], w: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The time-known parts of one projection row's four stage values over a block, per member:
    :func:`~.affine_rk4._stage_constants` with the member axis last (same operations, same order).

    ``forcing`` is the row's forcing table per member (2, 3, 3, N); ``base`` and ``w`` are (b, N).
    """
    return stage_constant_values(forcing[1], base, w)


def _batched_tables(
    systems: Sequence[AffineLoop], h: float, rows: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """:func:`~.affine_rk4.rk4_tables` for all members at once: Phi_4, G, the stacked stage rows
    Q and the forcing tables, per member (leading axis), by the same RK4 recursion
    (:func:`~.affine_rk4.rk4_linear_step` on the stacked M) and the same products, member by member
    one BLAS call each, so that every table equals the single run's.

    ``rows`` are the projection rows, each (N_members, N).
    """
    M = np.array([s.M for s in systems])
    size, N = M.shape[0], M.shape[1]
    zero = np.zeros((N, 1))
    Phi = rk4_linear_step(M, h, np.eye(N), (zero,) * 4)
    columns = []
    for B in (np.array([s.Bu for s in systems]), np.array([s.Bd for s in systems])):
        Bc = B[:, :, None]
        for i in range(4):
            f = tuple(Bc if j == i else zero for j in range(4))
            columns.append(rk4_linear_step(M, h, zero, f)[:, :, 0])
    G = np.stack(columns, axis=2)
    stage_rows, forcing = [], []
    Bs = (np.array([s.Bu for s in systems]), np.array([s.Bd for s in systems]))
    for P in rows:
        PM = np.matmul(P[:, None, :], M)[:, 0]
        PM2 = np.matmul(PM[:, None, :], M)[:, 0]
        PM3 = np.matmul(PM2[:, None, :], M)[:, 0]
        stage_rows.append(np.stack(stage_row_values(P, PM, PM2, PM3, h), axis=1))
        table = np.zeros((2, 3, 3, size))
        for part, B in enumerate(Bs):
            fill_forcing(table[part], h, _bdot(P, B), _bdot(PM, B), _bdot(PM2, B))
        forcing.append(table)
    return Phi, G, np.concatenate(stage_rows, axis=1), forcing


def _run_continuous(
    loops: list[ClosedLoop],
    steps: int,
    dt: float,
    t: np.ndarray,
    scale: np.ndarray,
    acc: _Indices,
    alpha_index: int | None,
    keep: bool,
    block: int,
) -> tuple[np.ndarray, list[SimulationResult] | None]:
    """The continuous mode: :func:`~.affine_rk4.simulate_affine` vectorised over the members."""
    size, h = len(loops), dt
    # Per member: start the controller (sigma(0)) and compose the affine loop.
    systems, X0s = [], []
    for loop in loops:
        _, X0 = continuous_closed_loop(loop)
        systems.append(affine_loop(loop))
        X0s.append(X0)
    s0 = systems[0]
    _structure_check([(s.n, s.ng, s.p) for s in systems], "state dimensions (n, n_g, p)")
    switching = bool(s0.law.switching_gain)
    _structure_check([bool(s.law.switching_gain) for s in systems], "switching")
    has_d = s0.internal_index is not None
    _structure_check([lp.plant.internal.function for lp in loops], "internal disturbance")
    N = s0.N
    # Projection rows: the law, sigma (when it switches), the state d_int reads.
    rows = [np.array([s.K for s in systems])]
    if switching:
        rows.append(np.array([s.S for s in systems]))
    if has_d:
        rows.append(np.eye(N)[[s.internal_index for s in systems]])
    Phi, G, Q, forcing = _batched_tables(systems, h, rows)
    q = Q.shape[1]
    xb, pb = 8, 8 + N
    width = pb + q
    W = np.empty((size, N + q, 8 + N))
    W[:, :N, :8], W[:, :N, 8:] = G, Phi
    W[:, N:, :8], W[:, N:, 8:] = np.matmul(Q, G), np.matmul(Q, Phi)
    X0 = np.array(X0s)
    QX0 = _bmv(Q, X0)

    def terms(j: int, i: int) -> list[tuple[np.ndarray, int, str]]:
        """The forcing terms of stage i (2..4) of row j in the single run's order:
        (coefficient, stage, 'u' or 'd') for u_1, d_1, u_2, d_2, ..."""
        out = []
        for jj in range(1, i):
            out.append((forcing[j][0, i - 2, jj - 1], jj, "u"))
            if has_d:
                out.append((forcing[j][1, i - 2, jj - 1], jj, "d"))
        return out

    k_terms = {i: terms(0, i) for i in (2, 3, 4)}
    s_terms = {i: terms(1, i) for i in (2, 3, 4)} if switching else {}
    e_terms = {i: terms(len(forcing) - 1, i) for i in (2, 3, 4)} if has_d else {}
    if switching:
        s_fn = _reaching([lp.controller for lp in loops])
        g = np.array([float(s.law.switching_gain) for s in systems])
        s_r = np.array([s.s_r for s in systems])
    if has_d:
        d_fn = _internal_math(
            loops[0].plant.internal.function, np.array([lp.plant.internal.gain for lp in loops])
        )
    lo = np.array([float(lp.controller.saturation.lower) for lp in loops])
    hi = np.array([float(lp.controller.saturation.upper) for lp in loops])
    saturating = bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
    law_r = np.array([s.law.r for s in systems])
    decay = np.array([s.law.decay for s in systems])
    decay_rate = np.array([s.law.decay_rate for s in systems])
    t0 = np.array([lp.controller.t0 for lp in loops])
    common_decay = bool(np.all(decay_rate == decay_rate[0]) and np.all(t0 == t0[0]))
    unit_scale = bool(np.all(scale == 1.0))

    t_half, t_full = t + 0.5 * h, t + h
    r3 = stage_profile(loops[0].setpoint, t, t_half, t_full)
    w3 = stage_profile(loops[0].disturbance, t, t_half, t_full)
    times = (t, t_half, t_full)
    iS, iE = 4, q - 4
    C = np.array([lp.plant.C[0] for lp in loops])
    common_C = bool(np.all(C == C[0]))

    first_bad = np.full(size, steps + 1, dtype=np.int64)
    alive = np.ones(size, dtype=bool)
    start_bad = ~(np.max(np.abs(X0), axis=1) < DIVERGENCE_BOUND)
    first_bad[start_bad] = 0
    alive[start_bad] = False

    # One row per sample, [u_1..u_4, e_1..e_4 | X | Q X] (width) x members, the member axis
    # contiguous; a step maps row k to row k + 1.
    if keep:
        R_all = np.zeros((steps + 1, width, size))
        V_all = np.zeros((steps + 1, size))
    else:
        R_blk = np.zeros((block + 1, width, size))
    R0 = R_all if keep else R_blk
    R0[0, xb:pb] = X0.T
    R0[0, pb:] = QX0.T
    R0[0][:, start_bad] = 0.0

    def constants(k: int, end: int) -> tuple[tuple[np.ndarray, ...], ...]:
        """Per-step constants of steps k..end (inclusive), each (b, N): the stage constants of
        the law's, sigma's and d_int's rows, and w at the three stage times."""
        sl = slice(k, end + 1)
        if unit_scale:  # w_i = w: the single runs' values, shared
            w = tuple(w3[i][sl, None] for i in range(3))
        else:
            w = tuple(w3[i][sl, None] * scale[None, :] for i in range(3))
        base = []
        for i in range(3):
            if common_decay:  # one exponential per time, as each member's run computes it
                e = np.exp(-decay_rate[0] * (times[i][sl] - t0[0]))[:, None]
            else:
                e = np.exp(-decay_rate[None, :] * (times[i][sl, None] - t0[None, :]))
            base.append(law_r[None, :] * r3[i][sl, None] + decay[None, :] * e)
        kc = _block_constants(forcing[0], (base[0], base[1], base[2]), w)
        sc: tuple[np.ndarray, ...] = ()
        if switching:
            sb = [s_r[None, :] * r3[i][sl, None] for i in range(3)]
            sc = _block_constants(forcing[1], (sb[0], sb[1], sb[2]), w)
        ec: tuple[np.ndarray, ...] = ()
        if has_d:
            z = np.zeros((end + 1 - k, size))
            ec = _block_constants(forcing[-1], (z, z, z), w)
        return kc, sc, ec, w

    # Without switching and d_int (GESOBC, EGESOBC, the proposed law) and with a saturation, the
    # steps go through a loop with the same operations and less Python around them.
    fast = saturating and not switching and not has_d
    k_coef = [[c for c, _, _ in k_terms[i]] for i in (2, 3, 4)]
    E = np.empty((4, size))  # d_1..d_4
    v, s, xd, tmp = (np.empty(size) for _ in range(4))

    def combine(
        out: np.ndarray, P: np.ndarray, row_terms: list, const: np.ndarray, U: np.ndarray
    ) -> np.ndarray:
        """out = P + c_1 a_1 + c_2 a_2 + ... + const, added left to right as the single run does."""
        src = P
        for coef, stage, kind in row_terms:
            np.multiply(coef, U[stage - 1] if kind == "u" else E[stage - 1], out=tmp)
            np.add(src, tmp, out=out)
            src = out
        return np.add(src, const, out=out)

    def stage(i: int, jj: int, row: np.ndarray, kc: tuple, sc: tuple, ec: tuple) -> None:
        """Stage i (1..4) of the step from ``row``: the law's value into v, u_i = sat(v_i) into
        the row, d_i into E."""
        combine(v, row[pb + i - 1], k_terms.get(i, []), kc[i - 1][jj], row)
        if switching:
            combine(s, row[pb + iS + i - 1], s_terms.get(i, []), sc[i - 1][jj], row)
            np.add(v, np.multiply(g, s_fn(s), out=tmp), out=v)
        if saturating:
            np.minimum(np.maximum(v, lo, out=tmp), hi, out=row[i - 1])
        else:
            row[i - 1] = v
        if has_d:
            E[i - 1] = d_fn(combine(xd, row[pb + iE + i - 1], e_terms.get(i, []), ec[i - 1][jj], row))

    with np.errstate(all="ignore"):  # past a divergence only; such members are masked
        for k in range(0, steps, block):
            end = min(k + block, steps)
            b = end - k
            R = R_all[k : end + 1] if keep else R_blk[: b + 1]
            kc, sc, ec, (w1, w2, w4) = constants(k, end)
            if not has_d:  # e = w is known in advance
                R[:b, 4], R[:b, 5], R[:b, 6], R[:b, 7] = w1[:b], w2[:b], w2[:b], w4[:b]
            if fast:
                _fast_steps(R, b, W, pb, k_coef, kc, lo, hi, V_all[k:end] if keep else None)
            else:
                for jj in range(b):
                    row = R[jj]
                    for i in (1, 2, 3, 4):  # stages at t_k, t_k + h/2 (R2), t_k + h/2 (R3), t_k + h (R4)
                        stage(i, jj, row, kc, sc, ec)
                        if i == 1 and keep:
                            V_all[k + jj] = v
                    if has_d:
                        np.add(w1[jj], E[0], out=row[4])
                        np.add(w2[jj], E[1], out=row[5])
                        np.add(w2[jj], E[2], out=row[6])
                        np.add(w4[jj], E[3], out=row[7])
                    # (R1) and the next step's Q X: one gemv per member.
                    np.matmul(W, row[:pb].T[:, :, None], out=R[jj + 1, xb:].T[:, :, None])
            # Divergence: the first sample of the block whose X is non-finite or beyond the bound.
            ok = np.max(np.abs(R[1 : b + 1, xb:pb]), axis=1) < DIVERGENCE_BOUND
            new = alive & ~ok.all(axis=0)
            if new.any():
                first_bad[new] = k + 1 + np.argmin(ok[:, new], axis=0)
                alive &= ~new
            _add_block(acc, k, R[:b], C, common_C, xb, alpha_index, first_bad)
            R[b][:, ~alive] = 0.0  # frozen
            if not keep:
                R_blk[0] = R_blk[b]
        # The last sample: stage 1 only.
        kc, sc, ec, (w1, _, _) = constants(steps, steps)
        row = R_all[steps] if keep else R_blk[0]
        stage(1, 0, row, kc, sc, ec)
        if keep:
            V_all[steps] = v
        row[4] = w1[0] + E[0] if has_d else w1[0]
        _add_block(acc, steps, row[None], C, common_C, xb, alpha_index, first_bad)

    if not keep:
        return first_bad, None
    trajectories = []
    w_all = w3[0][:, None] * scale[None, :]
    for i, (sys, loop) in enumerate(zip(systems, loops, strict=True)):
        m = int(min(first_bad[i], steps + 1))
        diverged_at = float(t[m]) if m <= steps else None
        Ri = np.ascontiguousarray(R_all[:m, :, i])
        trajectories.append(
            trajectory_record(sys, loop, t[:m], Ri, V_all[:m, i].copy(), r3[0][:m], w_all[:m, i], diverged_at)
        )
    return first_bad, trajectories


def _fast_steps(
    R: np.ndarray,
    b: int,
    W: np.ndarray,
    pb: int,
    k_coef: list[list[np.ndarray]],
    kc: tuple[np.ndarray, ...],
    lo: np.ndarray,
    hi: np.ndarray,
    V: np.ndarray | None,
) -> None:
    """Steps 0..b-1 of a continuous block for a law without switching term and d_int: the
    stage values v_i = P_i + sum_(j<i) k_ij u_j + kc_i, u_i = sat(v_i) (R2-R4 of
    :mod:`.affine_rk4`, added left to right as there), then (R1); e = w is already in the rows."""
    add, mul, mx, mn, matmul = np.add, np.multiply, np.maximum, np.minimum, np.matmul
    (k21,), (k31, k32), (k41, k42, k43) = k_coef
    kc1, kc2, kc3, kc4 = kc
    v = np.empty(R.shape[2])
    tmp = np.empty_like(v)
    for jj in range(b):
        row = R[jj]
        u1, u2, u3, u4 = row[0], row[1], row[2], row[3]
        add(row[pb], kc1[jj], out=v)
        if V is not None:
            V[jj] = v
        mn(mx(v, lo, out=tmp), hi, out=u1)
        add(row[pb + 1], mul(k21, u1, out=tmp), out=v)
        add(v, kc2[jj], out=v)
        mn(mx(v, lo, out=tmp), hi, out=u2)
        add(row[pb + 2], mul(k31, u1, out=tmp), out=v)
        add(v, mul(k32, u2, out=tmp), out=v)
        add(v, kc3[jj], out=v)
        mn(mx(v, lo, out=tmp), hi, out=u3)
        add(row[pb + 3], mul(k41, u1, out=tmp), out=v)
        add(v, mul(k42, u2, out=tmp), out=v)
        add(v, mul(k43, u3, out=tmp), out=v)
        add(v, kc4[jj], out=v)
        mn(mx(v, lo, out=tmp), hi, out=u4)
        matmul(W, row[:pb].T[:, :, None], out=R[jj + 1, 8:].T[:, :, None])  # X starts at 8


def _add_block(
    acc: _Indices,
    k: int,
    R: np.ndarray,
    C: np.ndarray,
    common_C: bool,
    xb: int,
    alpha_index: int | None,
    first_bad: np.ndarray,
) -> None:
    """Feed the complete samples of a continuous block (rows [u, e | X | Q X] x members) to the
    indices."""
    n = C.shape[1]
    X = R[:, xb : xb + n]
    y = np.einsum("bji,j->bi", X, C[0]) if common_C else np.einsum("bji,ij->bi", X, C)
    alpha = X[:, alpha_index] if alpha_index is not None else None
    acc.add(k, y, R[:, 0], alpha, first_bad)


def _run_sampled(
    loops: list[ClosedLoop],
    steps: int,
    dt: float,
    t: np.ndarray,
    r: np.ndarray,
    scale: np.ndarray,
    counts: np.ndarray,
    delays: np.ndarray,
    substeps: int,
    acc: _Indices,
    alpha_index: int | None,
    keep: bool,
    block: int,
) -> tuple[np.ndarray, list[SimulationResult] | None]:
    """The sampled mode: the loop of :func:`~.simulation.simulate` (``mode="sampled"``, built
    from :mod:`.sampled`) vectorised over the members."""
    size = len(loops)
    plants = [lp.plant for lp in loops]
    observers = [lp.observer for lp in loops]
    controllers = [lp.controller for lp in loops]
    dims = [(p.n, o.n, o.k_d, c.state_dim) for p, o, c in zip(plants, observers, controllers, strict=True)]
    _structure_check(dims, "state dimensions (n, n_g, k_d, p)")
    _structure_check([o.measurement_hold for o in observers], "measurement hold")
    _structure_check([p.internal.function for p in plants], "internal disturbance")
    n, ng, k_d, p = plants[0].n, observers[0].n, observers[0].k_d, controllers[0].state_dim
    foh = observers[0].measurement_hold == "foh"
    w_base = np.array([loops[0].disturbance(v) for v in t.tolist()], dtype=float)
    w_all = w_base[:, None] * scale[None, :]  # ScaledProfile: scale * w(t)

    # Sample 0 by the members' own objects: observer start, controller reset (sigma(0)), output.
    x = np.zeros((size, n))
    z = np.zeros((size, ng))
    zeta = np.zeros((size, p))
    first_bad = np.full(size, steps + 1, dtype=np.int64)
    rec0 = np.zeros((size, 7))  # y, d, u, v, sigma, sigma*, d-hat rate
    laws = []
    for i, (loop, plant, observer, controller) in enumerate(
        zip(loops, plants, observers, controllers, strict=True)
    ):
        x0 = loop.initial_states()[0]
        x[i] = x0
        if not (np.max(np.abs(x0), initial=0.0) < DIVERGENCE_BOUND):
            first_bad[i] = 0
        y0 = plant.output(x0)
        ym0 = Sensor(counts_per_rev=int(counts[i])).quantize(y0)
        z[i] = observer.initial_state(loop.x_hat0, ym0)
        est = observer.estimate(z[i], ym0)
        r0, w0 = float(r[0]), float(w_all[0, i])
        zeta[i] = controller.reset(float(t[0]), est, r0)
        out = controller.output(float(t[0]), zeta[i], est, r0)
        rec0[i] = (
            y0,
            plant.disturbance(x0, w0),
            out.u,
            out.u_unsaturated,
            out.sigma,
            out.sigma_star,
            est.d_hat_rate,
        )
        laws.append(controller.affine_law())
    _structure_check([(len(lw.derivatives), lw.reading, bool(lw.switching_gain)) for lw in laws],
                     "the law's form (d-hat derivatives, reading, switching)")  # fmt: skip
    m = len(laws[0].derivatives)
    reading = laws[0].reading
    switching = bool(laws[0].switching_gain)
    if m > 1:
        available = max(1, k_d) if reading == "estimate_rate" else k_d
        if m - 1 > available:
            raise ConfigurationError(
                f"{controllers[0].name}: the law needs d-hat^({m - 1}) but the observer has k_d = {k_d}"
            )

    # Per-member matrices, taken from the objects (the equations stay where they are).
    A = np.array([pl.A for pl in plants])
    Bu = np.array([pl.Bu[:, 0] for pl in plants])
    Bf = np.array([pl.Bf[:, 0] for pl in plants])
    Cp = np.array([pl.C[0] for pl in plants])
    function = plants[0].internal.function
    has_d = function != "none"
    if has_d:
        d_gain = np.array([pl.internal.gain for pl in plants])
        d_state = np.array([pl.internal.state for pl in plants])
        d_fn = _internal_numpy(function, d_gain)
    members = np.arange(size)
    disc = [o.discretize(dt) for o in observers]
    Phi_o = np.array([d[0] for d in disc])
    G0 = np.array([d[1][:, 0] for d in disc])
    G1 = np.array([d[1][:, 1] for d in disc])
    G2 = np.array([d[1][:, 2] for d in disc])
    Cg = np.array([o.Cg[0] for o in observers])
    y_state, zy_state = _unit_row(Cp), _unit_row(Cg)
    Ln = np.array([float(o.L[n, 0]) for o in observers])
    Kx = np.array([lw.x_hat for lw in laws])
    Dk = np.array([lw.derivatives for lw in laws]).reshape(size, m)
    lr = np.array([lw.r for lw in laws])
    decay = np.array([lw.decay for lw in laws])
    decay_rate = np.array([lw.decay_rate for lw in laws])
    t0 = np.array([c.t0 for c in controllers])
    any_decay = bool(np.any(decay))
    if p:
        for c in controllers:
            if not isinstance(c, EGESOBC):
                raise ConfigurationError(f"batch: controller {c.name!r} has dynamics other than EGESOBC's")
        zoh = [compensator_zoh(c.compensator, dt) for c in controllers]  # type: ignore[attr-defined]
        Phi_c = np.array([zh[0] for zh in zoh])
        Gd = np.array([zh[1] for zh in zoh])
        Kz = np.array([lw.zeta for lw in laws])
    smc = all(isinstance(c, _SlidingModeController) for c in controllers)
    if switching or (keep and smc):
        if not smc:
            raise ConfigurationError("batch: a switching member without a sliding surface")
        c_row = np.array([c.surface.c[0] for c in controllers])  # type: ignore[attr-defined]
        c_d = np.array([c.surface.c_d for c in controllers])  # type: ignore[attr-defined]
        xru = np.array([c.x_ref(1.0) for c in controllers])
        if not np.all(xru == np.array([c._x_ref_unit for c in controllers])):  # x_ref(r) = r x_ref(1)
            raise ConfigurationError("batch: a controller's x_ref is not r x_ref(1)")
    if switching:
        s_fn = _reaching(controllers)
        gsw = np.array([lw.switching_gain for lw in laws])
    lo = np.array([float(c.saturation.lower) for c in controllers])
    hi = np.array([float(c.saturation.upper) for c in controllers])
    quantized = counts > 0
    q_step = np.where(quantized, 2.0 * math.pi / np.where(quantized, counts, 1), 1.0)
    any_quantized = bool(quantized.any())
    D = int(delays.max())
    ring = np.zeros((D + 1, size))

    def quantize(y: np.ndarray) -> np.ndarray:
        if not any_quantized:
            return y
        return np.where(quantized, np.rint(y / q_step) * q_step, y)

    def derivative(xs: np.ndarray, bu: np.ndarray, bf_d: np.ndarray | None, w: np.ndarray) -> np.ndarray:
        """plant.derivative (eq. 1): A x + Bu u + Bf d, with Bu u (and Bf d when d does not
        depend on x) formed once a sample."""
        if bf_d is None:
            d = d_fn(xs[members, d_state]) + w
            bf_d = Bf * d[:, None]
        return (_bmv(A, xs) + bu) + bf_d

    h = dt / substeps
    half = 0.5 * h
    sixth = h / 6.0

    def plant_step(xs: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """SampledPlant.step: integrators.rk4_step with u and w held."""
        bu = Bu * u[:, None]
        bf_d = None if has_d else Bf * (0.0 + w)[:, None]
        for _ in range(substeps):
            k1 = derivative(xs, bu, bf_d, w)
            k2 = derivative(xs + half * k1, bu, bf_d, w)
            k3 = derivative(xs + half * k2, bu, bf_d, w)
            k4 = derivative(xs + h * k3, bu, bf_d, w)
            xs = xs + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return xs

    # Buffers of one block (or of the whole run with keep): x, z, y, u per sample.
    rows = steps + 1 if keep else block
    Xb = np.zeros((rows, size, n))
    Zb = np.zeros((rows, size, ng))
    Yb = np.zeros((rows, size))
    Ub = np.zeros((rows, size))
    if keep:
        extra = np.zeros((steps + 1, size, 5))  # d, v, sigma, sigma*, d-hat rate
    ym = quantize(rec0[:, 0])
    ring[0] = ym
    y_prev = ym.copy()
    u = rec0[:, 2].copy()
    held = z[:, n].copy()
    alive = first_bad > 0
    x[~alive] = 0.0
    # Running maxima of |x| and |z| over the block: a member whose maxima stay below the bound
    # did not diverge in it; only the others are scanned sample by sample.
    max_x = np.zeros((size, n))
    max_z = np.zeros((size, ng))
    abs_x = np.empty((size, n))
    abs_z = np.empty((size, ng))

    def flush(k0: int, b: int) -> None:
        """Divergence check and indices of samples k0..k0+b-1 (rows of the buffers).

        Sample k diverges when x_k or the observer state of sample k - 1 is beyond the bound
        (``simulate``'s check at the top of sample k), so the block's last z decides about
        sample k0 + b already here (the samples a member records end in this block then).
        """
        o = k0 if keep else 0
        Xs, Zs = Xb[o : o + b], Zb[o : o + b]
        flagged = alive & ~((max_x < DIVERGENCE_BOUND).all(axis=1) & (max_z < DIVERGENCE_BOUND).all(axis=1))
        if flagged.any():
            sel = np.flatnonzero(flagged)
            ok = np.ones((b + 1, len(sel)), dtype=bool)
            ok[:b] &= np.max(np.abs(Xs[:, sel]), axis=2) < DIVERGENCE_BOUND
            ok[1:] &= np.max(np.abs(Zs[:, sel]), axis=2) < DIVERGENCE_BOUND
            if k0 + b > steps:  # the last sample's z is never checked
                ok = ok[:b]
            new = ~ok.all(axis=0)
            first_bad[sel[new]] = k0 + np.argmin(ok[:, new], axis=0)
            alive[sel[new]] = False
        alpha = Xs[:, :, alpha_index] if alpha_index is not None else None
        acc.add(k0, Yb[o : o + b], Ub[o : o + b], alpha, first_bad)
        max_x[...] = 0.0
        max_z[...] = 0.0

    with np.errstate(all="ignore"):  # past a divergence only; such members are masked
        Xb[0], Zb[0], Yb[0], Ub[0] = x, z, rec0[:, 0], u
        np.abs(x, out=max_x)
        if keep:
            extra[0] = rec0[:, [1, 3, 4, 5, 6]]
        k0, row = 0, 1
        for k in range(1, steps + 1):
            if row == rows:
                flush(k0, row)
                dead = ~alive
                x[dead], z[dead], zeta[dead], u[dead], y_prev[dead], held[dead] = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
                k0, row = k, 0
            tk, rk = float(t[k]), float(r[k])
            x = plant_step(x, u, w_all[k - 1])
            y = x[:, y_state].copy() if y_state is not None else _bdot(Cp, x)
            ym = quantize(y)
            if D:
                ring[k % (D + 1)] = ym
                ym = ring[np.maximum(k - delays, 0) % (D + 1), members]
            # Observer: exact ZOH/FOH step from the previous sample, then the estimate.
            z = _bmv(Phi_o, z) + G0 * u[:, None] + G1 * y_prev[:, None]
            if foh:
                z = z + G2 * ((ym - y_prev) / dt)[:, None]
            y_prev = ym
            innovation = ym - (z[:, zy_state] if zy_state is not None else _bdot(Cg, z))
            rate = (z[:, n + 1] if k_d >= 1 else 0.0) + Ln * innovation
            # Controller: its own state stepped with the previous estimate held, then the law.
            if p:
                zeta = _bmv(Phi_c, zeta) + Gd * held[:, None]
            held = z[:, n].copy()
            v = _bdot(Kx, z[:, :n]) + lr * rk
            if m:
                v += Dk[:, 0] * z[:, n]
            if m > 1:
                v += Dk[:, 1] * (rate if reading == "estimate_rate" else (z[:, n + 1] if k_d >= 1 else 0.0))
                if m > 2:
                    v += _bdot(Dk[:, 2:], np.ascontiguousarray(z[:, n + 2 : n + m]))
            if p:
                v += _bdot(Kz, zeta)
            if any_decay:
                v += decay * np.exp(-decay_rate * (tk - t0))
            if switching or (keep and smc):
                sigma = _bdot(c_row, z[:, :n] - rk * xru) + c_d * z[:, n]
            if switching:
                v += gsw * s_fn(sigma)
            u = np.minimum(np.maximum(v, lo), hi)
            o = k if keep else row
            Xb[o], Zb[o], Yb[o], Ub[o] = x, z, y, u
            np.maximum(max_x, np.abs(x, out=abs_x), out=max_x)
            np.maximum(max_z, np.abs(z, out=abs_z), out=max_z)
            if keep:
                d_rec = (d_fn(x[members, d_state]) if has_d else 0.0) + w_all[k]
                extra[k, :, 0], extra[k, :, 1], extra[k, :, 4] = d_rec, v, rate
                extra[k, :, 2] = sigma if smc else math.nan
            row += 1
        flush(k0, row)

    if not keep:
        return first_bad, None
    trajectories = []
    for i, (loop, controller) in enumerate(zip(loops, controllers, strict=True)):
        mi = int(min(first_bad[i], steps + 1))
        ti = t[:mi]
        sigma_i = extra[:mi, i, 2]
        if smc:
            sigma_i = sigma_i.copy()
            sigma_star = sigma_i - reaching_function_values(controller, ti)
            if mi:  # sample 0 as the controller's own output gave it
                sigma_i[0], sigma_star[0] = rec0[i, 4], rec0[i, 5]
        else:
            sigma_star = np.full(mi, math.nan)
        trajectories.append(
            SimulationResult(
                t=ti.copy(),
                x=Xb[:mi, i].copy(),
                z=Zb[:mi, i].copy(),
                y=Yb[:mi, i].copy(),
                r=r[:mi].copy(),
                w=w_all[:mi, i].copy(),
                d=extra[:mi, i, 0].copy(),
                u=Ub[:mi, i].copy(),
                u_unsaturated=extra[:mi, i, 1].copy(),
                sigma=sigma_i,
                sigma_star=sigma_star,
                d_hat_rate=extra[:mi, i, 4].copy(),
                mode="sampled",
                controller=controller.name,
                n=loop.plant.n,
                diverged_at=float(t[mi]) if mi <= steps else None,
            )
        )
    return first_bad, trajectories
