"""The batch engine's sampled mode: the loop of :func:`~.simulation.simulate` (``mode="sampled"``,
built from :mod:`.sampled`) vectorised over the members.

The plant by RK4 with u and w held (eq. 1), the encoder (quantization, delay), the exact ZOH
observer step (eq. 7 discretised by ``ExtendedStateObserver.discretize``) and estimate, the
EGESOBC compensator's ZOH step (``compensator_zoh``), the law (:class:`~.controllers.AffineLaw`)
and the saturation, each with every matrix product a stacked ``matmul`` (one BLAS call per
member, as in the single run). The stages of a run: sample 0 by the members' own objects
(:func:`_start`), the per-member matrices (:class:`SampledBatch`), the samples of a block
(:func:`_steps`), the divergence check and indices of a block (:func:`_flush`), the records
(:func:`_records`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .affine_rk4 import reaching_function_values
from .batch_indices import StreamingIndices
from .batch_ops import bdot, bmv, internal_numpy, reaching, structure_check, unit_row
from .closed_loop import ClosedLoop
from .compensator import compensator_zoh
from .controllers import EGESOBC, AffineLaw, _SlidingModeController
from .errors import ConfigurationError
from .result import SimulationResult
from .sampled import rk4_period
from .sensor import Sensor
from .simulation import DIVERGENCE_BOUND


def check_structure(loops: list[ClosedLoop]) -> None:
    """The members of a sampled batch share one structure: state dimensions, the observer's
    measurement hold and the internal disturbance's function."""
    plants = [lp.plant for lp in loops]
    observers = [lp.observer for lp in loops]
    controllers = [lp.controller for lp in loops]
    dims = [(p.n, o.n, o.k_d, c.state_dim) for p, o, c in zip(plants, observers, controllers, strict=True)]
    structure_check(dims, "state dimensions (n, n_g, k_d, p)")
    structure_check([o.measurement_hold for o in observers], "measurement hold")
    structure_check([p.internal.function for p in plants], "internal disturbance")


@dataclass
class _Start:
    """Sample 0 of every member: x, z, zeta, the recorded scalars (y, d, u, v, sigma, sigma*,
    d-hat rate), the laws, and the members whose x(0) is beyond the bound (first_bad 0)."""

    x: np.ndarray
    z: np.ndarray
    zeta: np.ndarray
    rec0: np.ndarray
    laws: list[AffineLaw]
    first_bad: np.ndarray


def _start(
    loops: list[ClosedLoop], steps: int, t: np.ndarray, r: np.ndarray, w_all: np.ndarray, counts: np.ndarray
) -> _Start:
    """Sample 0 by the members' own objects: observer start, controller reset (sigma(0)), output."""
    size = len(loops)
    n, ng, p = loops[0].plant.n, loops[0].observer.n, loops[0].controller.state_dim
    s = _Start(
        x=np.zeros((size, n)),
        z=np.zeros((size, ng)),
        zeta=np.zeros((size, p)),
        rec0=np.zeros((size, 7)),
        laws=[],
        first_bad=np.full(size, steps + 1, dtype=np.int64),
    )
    for i, loop in enumerate(loops):
        plant, observer, controller = loop.plant, loop.observer, loop.controller
        x0 = loop.initial_states()[0]
        s.x[i] = x0
        if not (np.max(np.abs(x0), initial=0.0) < DIVERGENCE_BOUND):
            s.first_bad[i] = 0
        y0 = plant.output(x0)
        ym0 = Sensor(counts_per_rev=int(counts[i])).quantize(y0)
        s.z[i] = observer.initial_state(loop.x_hat0, ym0)
        est = observer.estimate(s.z[i], ym0)
        r0, w0 = float(r[0]), float(w_all[0, i])
        s.zeta[i] = controller.reset(float(t[0]), est, r0)
        out = controller.output(float(t[0]), s.zeta[i], est, r0)
        s.rec0[i] = (y0, plant.disturbance(x0, w0), out.u, out.u_unsaturated, out.sigma, out.sigma_star,
                     est.d_hat_rate)  # fmt: skip
        s.laws.append(controller.affine_law())
    return s


class SampledBatch:
    """The per-member matrices of the sampled loop, taken from the objects (the equations stay
    where they are): plant (eq. 1), observer ZOH step (eq. 7), law, compensator, surface,
    saturation and sensor. Built after sample 0 (the laws depend on sigma(0))."""

    def __init__(
        self, loops: list[ClosedLoop], laws: list[AffineLaw], dt: float, counts: np.ndarray, keep: bool
    ) -> None:
        plants = [lp.plant for lp in loops]
        observers = [lp.observer for lp in loops]
        controllers = [lp.controller for lp in loops]
        self.size = len(loops)
        self.n, self.ng, self.k_d = plants[0].n, observers[0].n, observers[0].k_d
        self.p = controllers[0].state_dim
        self.foh = observers[0].measurement_hold == "foh"
        self.members = np.arange(self.size)
        self._law_form(controllers, laws)
        self._plant(plants)
        self._observer(observers, dt)
        self._law(controllers, laws, dt, keep)
        quantized = counts > 0
        self.quantized = quantized
        self.q_step = np.where(quantized, 2.0 * math.pi / np.where(quantized, counts, 1), 1.0)
        self.any_quantized = bool(quantized.any())

    def _plant(self, plants: list[Any]) -> None:
        self.plants = plants
        self.A = np.array([pl.A for pl in plants])
        self.Bu = np.array([pl.Bu[:, 0] for pl in plants])
        self.Bf = np.array([pl.Bf[:, 0] for pl in plants])
        self.Cp = np.array([pl.C[0] for pl in plants])
        function = plants[0].internal.function
        self.has_d = function != "none"
        self.d_fn: Callable[[np.ndarray], np.ndarray] | None = None
        if self.has_d:
            self.d_state = np.array([pl.internal.state for pl in plants])
            self.d_fn = internal_numpy(function, np.array([pl.internal.gain for pl in plants]))
        self.y_state = unit_row(self.Cp)

    def _observer(self, observers: list[Any], dt: float) -> None:
        disc = [o.discretize(dt) for o in observers]
        self.Phi_o = np.array([d[0] for d in disc])
        self.G0 = np.array([d[1][:, 0] for d in disc])
        self.G1 = np.array([d[1][:, 1] for d in disc])
        self.G2 = np.array([d[1][:, 2] for d in disc])
        self.Cg = np.array([o.Cg[0] for o in observers])
        self.zy_state = unit_row(self.Cg)
        self.Ln = np.array([float(o.L[self.n, 0]) for o in observers])

    def _law_form(self, controllers: list[Any], laws: list[AffineLaw]) -> None:
        structure_check([(len(lw.derivatives), lw.reading, bool(lw.switching_gain)) for lw in laws],
                        "the law's form (d-hat derivatives, reading, switching)")  # fmt: skip
        self.m = m = len(laws[0].derivatives)
        self.reading = laws[0].reading
        self.switching = bool(laws[0].switching_gain)
        k_d = self.k_d
        if m > 1:
            available = max(1, k_d) if self.reading == "estimate_rate" else k_d
            if m - 1 > available:
                raise ConfigurationError(
                    f"{controllers[0].name}: the law needs d-hat^({m - 1}) but the observer has k_d = {k_d}"
                )

    def _law(self, controllers: list[Any], laws: list[AffineLaw], dt: float, keep: bool) -> None:
        m = self.m
        self.Kx = np.array([lw.x_hat for lw in laws])
        self.Dk = np.array([lw.derivatives for lw in laws]).reshape(self.size, m)
        self.lr = np.array([lw.r for lw in laws])
        self.decay = np.array([lw.decay for lw in laws])
        self.decay_rate = np.array([lw.decay_rate for lw in laws])
        self.t0 = np.array([c.t0 for c in controllers])
        self.any_decay = bool(np.any(self.decay))
        if self.p:
            for c in controllers:
                if not isinstance(c, EGESOBC):
                    raise ConfigurationError(
                        f"batch: controller {c.name!r} has dynamics other than EGESOBC's"
                    )
            zoh = [compensator_zoh(c.compensator, dt) for c in controllers]
            self.Phi_c = np.array([zh[0] for zh in zoh])
            self.Gd = np.array([zh[1] for zh in zoh])
            self.Kz = np.array([lw.zeta for lw in laws])
        self.smc = all(isinstance(c, _SlidingModeController) for c in controllers)
        self.sigma_needed = self.switching or (keep and self.smc)
        if self.sigma_needed:
            if not self.smc:
                raise ConfigurationError("batch: a switching member without a sliding surface")
            self.c_row = np.array([c.surface.c[0] for c in controllers])
            self.c_d = np.array([c.surface.c_d for c in controllers])
            self.xru = np.array([c.x_ref(1.0) for c in controllers])
            if not np.all(
                self.xru == np.array([c._x_ref_unit for c in controllers])
            ):  # x_ref(r) = r x_ref(1)
                raise ConfigurationError("batch: a controller's x_ref is not r x_ref(1)")
        if self.switching:
            self.s_fn = reaching(controllers)
            self.gsw = np.array([lw.switching_gain for lw in laws])
        self.lo = np.array([float(c.saturation.lower) for c in controllers])
        self.hi = np.array([float(c.saturation.upper) for c in controllers])

    def quantize(self, y: np.ndarray) -> np.ndarray:
        """The encoder's reading of y (each member's counts per revolution; 0 = exact)."""
        if not self.any_quantized:
            return y
        return np.where(self.quantized, np.rint(y / self.q_step) * self.q_step, y)

    def plant_stepper(
        self, dt: float, substeps: int
    ) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """``plant_step(x, u, w)``: SampledPlant.step, integrators.rk4_step with u and w held
        (without an internal term: the period's RK4 polynomial, :func:`~.sampled.rk4_period`)."""
        A, Bu, Bf, has_d, d_fn, members = self.A, self.Bu, self.Bf, self.has_d, self.d_fn, self.members
        if not has_d:
            periods = [rk4_period(pl, dt, substeps) for pl in self.plants]
            M = np.array([p[0] for p in periods])
            nu, nf = np.array([p[1] for p in periods]), np.array([p[2] for p in periods])

            def linear_step(xs: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
                return bmv(M, xs) + nu * u[:, None] + nf * w[:, None]

            return linear_step
        d_state = self.d_state if has_d else None

        def derivative(xs: np.ndarray, bu: np.ndarray, bf_d: np.ndarray | None, w: np.ndarray) -> np.ndarray:
            """plant.derivative (eq. 1): A x + Bu u + Bf d, with Bu u (and Bf d when d does not
            depend on x) formed once a sample."""
            if bf_d is None:
                d = d_fn(xs[members, d_state]) + w
                bf_d = Bf * d[:, None]
            return (bmv(A, xs) + bu) + bf_d

        h = dt / substeps
        half = 0.5 * h
        sixth = h / 6.0

        def plant_step(xs: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
            bu = Bu * u[:, None]
            bf_d = None if has_d else Bf * (0.0 + w)[:, None]
            for _ in range(substeps):
                k1 = derivative(xs, bu, bf_d, w)
                k2 = derivative(xs + half * k1, bu, bf_d, w)
                k3 = derivative(xs + half * k2, bu, bf_d, w)
                k4 = derivative(xs + h * k3, bu, bf_d, w)
                xs = xs + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            return xs

        return plant_step


@dataclass
class _State:
    """The loop's state between samples and the buffers of one block (or of the whole run with
    ``keep``): x, z, y, u per sample, the extra records, the running maxima of |x| and |z|."""

    x: np.ndarray
    z: np.ndarray
    zeta: np.ndarray
    u: np.ndarray
    y_prev: np.ndarray
    held: np.ndarray
    ring: np.ndarray
    first_bad: np.ndarray
    alive: np.ndarray
    Xb: np.ndarray
    Zb: np.ndarray
    Yb: np.ndarray
    Ub: np.ndarray
    extra: np.ndarray | None
    max_x: np.ndarray
    max_z: np.ndarray

    def freeze_dead(self) -> None:
        """Members that diverged: their state set to zero (they stay masked)."""
        dead = ~self.alive
        self.x[dead], self.z[dead], self.zeta[dead] = 0.0, 0.0, 0.0
        self.u[dead], self.y_prev[dead], self.held[dead] = 0.0, 0.0, 0.0


def _initial_state(
    sb: SampledBatch, s0: _Start, delays: np.ndarray, steps: int, rows: int, keep: bool
) -> _State:
    """The state after sample 0, and sample 0 in the buffers."""
    size, n, ng = sb.size, sb.n, sb.ng
    ym = sb.quantize(s0.rec0[:, 0])
    ring = np.zeros((int(delays.max()) + 1, size))
    ring[0] = ym
    alive = s0.first_bad > 0
    x = s0.x
    x[~alive] = 0.0
    st = _State(
        x=x, z=s0.z, zeta=s0.zeta, u=s0.rec0[:, 2].copy(), y_prev=ym.copy(), held=s0.z[:, n].copy(),
        ring=ring, first_bad=s0.first_bad, alive=alive, Xb=np.zeros((rows, size, n)),
        Zb=np.zeros((rows, size, ng)), Yb=np.zeros((rows, size)), Ub=np.zeros((rows, size)),
        extra=np.zeros((steps + 1, size, 5)) if keep else None,  # d, v, sigma, sigma*, d-hat rate
        max_x=np.zeros((size, n)), max_z=np.zeros((size, ng)),
    )  # fmt: skip
    st.Xb[0], st.Zb[0], st.Yb[0], st.Ub[0] = x, st.z, s0.rec0[:, 0], st.u
    np.abs(x, out=st.max_x)
    if st.extra is not None:
        st.extra[0] = s0.rec0[:, [1, 3, 4, 5, 6]]
    return st


# one piece: the sample loop of the sampled mode, every operation in the single run's order;
# split, its locals would become attribute look-ups or calls once a sample
def _steps(
    sb: SampledBatch,
    st: _State,
    k_first: int,
    k_end: int,
    o_first: int,
    t: np.ndarray,
    r: np.ndarray,
    w_all: np.ndarray,
    delays: np.ndarray,
    dt: float,
    plant_step: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> None:
    """Samples k_first .. k_end - 1 into the buffers' rows o_first, o_first + 1, ...: the plant
    step from the previous sample, the sensor, the observer's exact step and estimate, the
    controller's state and law, the saturation."""
    n, k_d, p, m, reading, foh = sb.n, sb.k_d, sb.p, sb.m, sb.reading, sb.foh
    y_state, zy_state, Cp, Cg, Phi_o, G0, G1, G2, Ln = (
        sb.y_state, sb.zy_state, sb.Cp, sb.Cg, sb.Phi_o, sb.G0, sb.G1, sb.G2, sb.Ln
    )  # fmt: skip
    Kx, Dk, lr, lo, hi = sb.Kx, sb.Dk, sb.lr, sb.lo, sb.hi
    any_decay, decay, decay_rate, t0 = sb.any_decay, sb.decay, sb.decay_rate, sb.t0
    Phi_c, Gd, Kz = (sb.Phi_c, sb.Gd, sb.Kz) if p else (None, None, None)
    switching, smc, sigma_needed = sb.switching, sb.smc, sb.sigma_needed
    if sigma_needed:
        c_row, c_d, xru = sb.c_row, sb.c_d, sb.xru
    if switching:
        s_fn, gsw = sb.s_fn, sb.gsw
    has_d, d_fn, members, quantize = sb.has_d, sb.d_fn, sb.members, sb.quantize
    d_state = sb.d_state if has_d else None
    x, z, zeta, u, y_prev, held, ring = st.x, st.z, st.zeta, st.u, st.y_prev, st.held, st.ring
    Xb, Zb, Yb, Ub, extra, max_x, max_z = st.Xb, st.Zb, st.Yb, st.Ub, st.extra, st.max_x, st.max_z
    abs_x, abs_z = np.empty_like(max_x), np.empty_like(max_z)
    D = len(ring) - 1
    o = o_first
    for k in range(k_first, k_end):
        tk, rk = float(t[k]), float(r[k])
        x = plant_step(x, u, w_all[k - 1])
        y = x[:, y_state].copy() if y_state is not None else bdot(Cp, x)
        ym = quantize(y)
        if D:
            ring[k % (D + 1)] = ym
            ym = ring[np.maximum(k - delays, 0) % (D + 1), members]
        # Observer: exact ZOH/FOH step from the previous sample, then the estimate.
        z = bmv(Phi_o, z) + G0 * u[:, None] + G1 * y_prev[:, None]
        if foh:
            z = z + G2 * ((ym - y_prev) / dt)[:, None]
        y_prev = ym
        innovation = ym - (z[:, zy_state] if zy_state is not None else bdot(Cg, z))
        rate = (z[:, n + 1] if k_d >= 1 else 0.0) + Ln * innovation
        # Controller: its own state stepped with the previous estimate held, then the law.
        if p:
            zeta = bmv(Phi_c, zeta) + Gd * held[:, None]
        held = z[:, n].copy()
        v = bdot(Kx, z[:, :n]) + lr * rk
        if m:
            v += Dk[:, 0] * z[:, n]
        if m > 1:
            v += Dk[:, 1] * (rate if reading == "estimate_rate" else (z[:, n + 1] if k_d >= 1 else 0.0))
            if m > 2:
                v += bdot(Dk[:, 2:], np.ascontiguousarray(z[:, n + 2 : n + m]))
        if p:
            v += bdot(Kz, zeta)
        if any_decay:
            v += decay * np.exp(-decay_rate * (tk - t0))
        if sigma_needed:
            sigma = bdot(c_row, z[:, :n] - rk * xru) + c_d * z[:, n]
        if switching:
            v += gsw * s_fn(sigma)
        u = np.minimum(np.maximum(v, lo), hi)
        Xb[o], Zb[o], Yb[o], Ub[o] = x, z, y, u
        np.maximum(max_x, np.abs(x, out=abs_x), out=max_x)
        np.maximum(max_z, np.abs(z, out=abs_z), out=max_z)
        if extra is not None:
            d_rec = (d_fn(x[members, d_state]) if has_d else 0.0) + w_all[k]
            extra[k, :, 0], extra[k, :, 1], extra[k, :, 4] = d_rec, v, rate
            extra[k, :, 2] = sigma if smc else math.nan
        o += 1
    st.x, st.z, st.zeta, st.u, st.y_prev, st.held = x, z, zeta, u, y_prev, held


def _flush(
    st: _State, acc: StreamingIndices, k0: int, b: int, steps: int, keep: bool, alpha_index: int | None
) -> None:
    """Divergence check and indices of samples k0..k0+b-1 (rows of the buffers).

    Sample k diverges when x_k or the observer state of sample k - 1 is beyond the bound
    (``simulate``'s check at the top of sample k), so the block's last z decides about
    sample k0 + b already here (the samples a member records end in this block then).
    Running maxima of |x| and |z| over the block: a member whose maxima stay below the bound
    did not diverge in it; only the others are scanned sample by sample.
    """
    first_bad, alive = st.first_bad, st.alive
    o = k0 if keep else 0
    Xs, Zs = st.Xb[o : o + b], st.Zb[o : o + b]
    flagged = alive & ~((st.max_x < DIVERGENCE_BOUND).all(axis=1) & (st.max_z < DIVERGENCE_BOUND).all(axis=1))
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
    acc.add(k0, st.Yb[o : o + b], st.Ub[o : o + b], alpha, first_bad)
    st.max_x[...] = 0.0
    st.max_z[...] = 0.0


def run_sampled(
    loops: list[ClosedLoop],
    steps: int,
    dt: float,
    t: np.ndarray,
    r: np.ndarray,
    scale: np.ndarray,
    counts: np.ndarray,
    delays: np.ndarray,
    substeps: int,
    acc: StreamingIndices,
    alpha_index: int | None,
    keep: bool,
    block: int,
) -> tuple[np.ndarray, list[SimulationResult] | None]:
    """The sampled mode: the loop of :func:`~.simulation.simulate` (``mode="sampled"``, built
    from :mod:`.sampled`) vectorised over the members.

    Returns each member's first diverged sample (steps + 1 when none) and, with ``keep``, the
    records; the indices go into ``acc`` block by block."""
    check_structure(loops)
    w_base = np.array([loops[0].disturbance(v) for v in t.tolist()], dtype=float)
    w_all = w_base[:, None] * scale[None, :]  # ScaledProfile: scale * w(t)
    s0 = _start(loops, steps, t, r, w_all, counts)
    sb = SampledBatch(loops, s0.laws, dt, counts, keep)
    plant_step = sb.plant_stepper(dt, substeps)
    rows = steps + 1 if keep else block
    st = _initial_state(sb, s0, delays, steps, rows, keep)
    with np.errstate(all="ignore"):  # past a divergence only; such members are masked
        k0, row = 0, 1  # the block starts at sample k0; its rows 0..row-1 are filled
        while True:
            count = min(rows - row, steps + 1 - (k0 + row))  # samples of this block still to do
            _steps(sb, st, k0 + row, k0 + row + count, row, t, r, w_all, delays, dt, plant_step)
            row += count
            if k0 + row > steps:
                break
            _flush(st, acc, k0, row, steps, keep, alpha_index)
            st.freeze_dead()
            k0, row = k0 + row, 0
        _flush(st, acc, k0, row, steps, keep, alpha_index)
    if not keep:
        return st.first_bad, None
    return st.first_bad, _records(loops, sb, st, s0.rec0, t, r, w_all, steps)


def _records(
    loops: list[ClosedLoop],
    sb: SampledBatch,
    st: _State,
    rec0: np.ndarray,
    t: np.ndarray,
    r: np.ndarray,
    w_all: np.ndarray,
    steps: int,
) -> list[SimulationResult]:
    """Each member's record, as :func:`~.simulation.simulate` gives it (sample 0's sigma and
    sigma* as the controller's own output gave them)."""
    assert st.extra is not None
    extra = st.extra
    trajectories = []
    for i, loop in enumerate(loops):
        controller = loop.controller
        mi = int(min(st.first_bad[i], steps + 1))
        ti = t[:mi]
        sigma_i = extra[:mi, i, 2]
        if sb.smc:
            sigma_i = sigma_i.copy()
            sigma_star = sigma_i - reaching_function_values(controller, ti)
            if mi:  # sample 0 as the controller's own output gave it
                sigma_i[0], sigma_star[0] = rec0[i, 4], rec0[i, 5]
        else:
            sigma_star = np.full(mi, math.nan)
        trajectories.append(
            SimulationResult(
                t=ti.copy(),
                x=st.Xb[:mi, i].copy(),
                z=st.Zb[:mi, i].copy(),
                y=st.Yb[:mi, i].copy(),
                r=r[:mi].copy(),
                w=w_all[:mi, i].copy(),
                d=extra[:mi, i, 0].copy(),
                u=st.Ub[:mi, i].copy(),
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
    return trajectories
