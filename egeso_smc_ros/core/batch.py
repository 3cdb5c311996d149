"""Batch engine: N closed loops simulated at once, vectorised over the members.

A batch is N :class:`~.closed_loop.ClosedLoop` members of one structure (same state dimensions,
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

This module is the engine's interface (the batches, :func:`simulate_batch`, :class:`BatchResult`);
the modes run in :mod:`.batch_continuous` and :mod:`.batch_sampled`, each split by stage (set-up,
steps, divergence, indices, records), on the vectorised operations of :mod:`.batch_ops`, with
the indices of :mod:`.batch_indices`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .affine_rk4 import affine_engine_problem, sample_times
from .batch_continuous import run_continuous
from .batch_indices import StreamingIndices
from .batch_sampled import run_sampled
from .closed_loop import ClosedLoop
from .errors import ConfigurationError
from .metrics import INDEX_NAMES
from .plant import LinearPlant
from .profiles import Profile
from .result import SimulationResult
from .sensor import Sensor
from .simulation import check_run_arguments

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


def _checked_members(
    loops: Sequence[ClosedLoop],
    mode: str,
    disturbance_scale: Sequence[float] | np.ndarray | None,
    counts_per_rev: Sequence[int] | np.ndarray | None,
    delay_samples: Sequence[int] | np.ndarray | None,
) -> tuple[list[ClosedLoop], np.ndarray, np.ndarray, np.ndarray]:
    """The members, checked (one structure, the same profiles, the affine engine applicable),
    each with its own copy of the controller (starting it, t0 and sigma(0), must not touch the
    caller's); and the per-member disturbance scale, encoder counts and delays."""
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
    copies = [
        ClosedLoop(
            lp.plant, lp.observer, copy.copy(lp.controller), lp.setpoint, lp.disturbance, lp.x0, lp.x_hat0
        )
        for lp in loops
    ]
    return copies, scale, counts, delays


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
    loops, scale, counts, delays = _checked_members(
        loops, mode, disturbance_scale, counts_per_rev, delay_samples
    )
    size = len(loops)
    steps = round(horizon / dt)
    t = sample_times(steps, dt)
    r = np.array([loops[0].setpoint(v) for v in t.tolist()], dtype=float)
    acc = StreamingIndices(size, t, r, transient_end)
    alpha_index = _deflection_index([lp.plant for lp in loops], deflection_state)
    if mode == "continuous":
        first_bad, trajectories = run_continuous(
            loops, steps, dt, t, scale, acc, alpha_index, keep_trajectories, int(block)
        )
    else:
        first_bad, trajectories = run_sampled(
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
