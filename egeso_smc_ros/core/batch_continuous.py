"""The batch engine's continuous mode: :func:`~.affine_rk4.simulate_affine` vectorised over
the members.

Classical RK4 of the stacked state X = [x, z, zeta] by projections (:mod:`.affine_rk4`): per
step, the four stage evaluations of saturation, switching term and d_int (R2-R4 there) are
vectorised over the members, and the step (R1) is one batched matrix-vector product
``W_i [u_1..u_4, e_1..e_4, X]`` (one BLAS gemv per member, the call the single run makes).
The stages of a run: the set-up (:func:`continuous_setup`: the members' affine loops and RK4
tables), the time-known constants of a block (:func:`block_constants`), the steps of a block
(:func:`stage_function`, :func:`_fast_steps`), the divergence check and the indices
(:func:`_divergence`, :func:`_add_block`), and the records (:func:`_records`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .affine_rk4 import (
    AffineLoop,
    affine_loop,
    fill_forcing,
    rk4_linear_step,
    stage_constant_values,
    stage_profile,
    stage_row_values,
    trajectory_record,
)
from .batch_indices import StreamingIndices
from .batch_ops import bdot, bmv, internal_math, reaching, structure_check
from .closed_loop import ClosedLoop
from .result import SimulationResult
from .simulation import DIVERGENCE_BOUND, continuous_closed_loop

#: Rows of a sample: [u_1..u_4, e_1..e_4 | X | Q X]; X starts here.
XB = 8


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
            fill_forcing(table[part], h, bdot(P, B), bdot(PM, B), bdot(PM2, B))
        forcing.append(table)
    return Phi, G, np.concatenate(stage_rows, axis=1), forcing


@dataclass
class ContinuousBatch:
    """The members of a continuous batch in affine form, and the tables of their RK4 steps.

    One row per sample, ``[u_1..u_4, e_1..e_4 | X | Q X]`` (``width`` entries, X from
    :data:`XB`, Q X from ``pb``) x members; a step maps row k to row k + 1 by ``W``.
    """

    loops: list[ClosedLoop]
    systems: list[AffineLoop]
    X0: np.ndarray
    W: np.ndarray
    Q: np.ndarray
    forcing: list[np.ndarray]
    pb: int
    width: int
    switching: bool
    has_d: bool
    saturating: bool
    k_terms: dict[int, list[tuple[np.ndarray, int, str]]]
    s_terms: dict[int, list[tuple[np.ndarray, int, str]]]
    e_terms: dict[int, list[tuple[np.ndarray, int, str]]]
    s_fn: Callable[[np.ndarray], np.ndarray] | None
    g: np.ndarray | None
    s_r: np.ndarray | None
    d_fn: Callable[[np.ndarray], np.ndarray] | None
    lo: np.ndarray
    hi: np.ndarray
    law_r: np.ndarray
    decay: np.ndarray
    decay_rate: np.ndarray
    t0: np.ndarray
    common_decay: bool
    scale: np.ndarray
    unit_scale: bool
    r3: tuple[np.ndarray, np.ndarray, np.ndarray]
    w3: tuple[np.ndarray, np.ndarray, np.ndarray]
    times: tuple[np.ndarray, np.ndarray, np.ndarray]
    C: np.ndarray

    @property
    def size(self) -> int:
        """Number of members."""
        return len(self.loops)

    @property
    def fast(self) -> bool:
        """Without switching and d_int (GESOBC, EGESOBC, the proposed law) and with a
        saturation, the steps go through a loop with the same operations and less Python."""
        return self.saturating and not self.switching and not self.has_d


def continuous_setup(loops: list[ClosedLoop], dt: float, t: np.ndarray, scale: np.ndarray) -> ContinuousBatch:
    """Start each member's controller (sigma(0)), compose its affine loop, and build the
    batched RK4 tables and the per-member constants of the law."""
    h = dt
    systems, X0s = [], []
    for loop in loops:
        _, X0 = continuous_closed_loop(loop)
        systems.append(affine_loop(loop))
        X0s.append(X0)
    s0 = systems[0]
    structure_check([(s.n, s.ng, s.p) for s in systems], "state dimensions (n, n_g, p)")
    switching = bool(s0.law.switching_gain)
    structure_check([bool(s.law.switching_gain) for s in systems], "switching")
    has_d = s0.internal_index is not None
    structure_check([lp.plant.internal.function for lp in loops], "internal disturbance")
    N = s0.N
    # Projection rows: the law, sigma (when it switches), the state d_int reads.
    rows = [np.array([s.K for s in systems])]
    if switching:
        rows.append(np.array([s.S for s in systems]))
    if has_d:
        rows.append(np.eye(N)[[s.internal_index for s in systems]])
    Phi, G, Q, forcing = _batched_tables(systems, h, rows)
    q = Q.shape[1]
    W = np.empty((len(loops), N + q, 8 + N))
    W[:, :N, :8], W[:, :N, 8:] = G, Phi
    W[:, N:, :8], W[:, N:, 8:] = np.matmul(Q, G), np.matmul(Q, Phi)
    lo = np.array([float(lp.controller.saturation.lower) for lp in loops])
    hi = np.array([float(lp.controller.saturation.upper) for lp in loops])
    decay_rate = np.array([s.law.decay_rate for s in systems])
    t0 = np.array([lp.controller.t0 for lp in loops])
    t_half, t_full = t + 0.5 * h, t + h
    return ContinuousBatch(
        loops=loops,
        systems=systems,
        X0=np.array(X0s),
        W=W,
        Q=Q,
        forcing=forcing,
        pb=XB + N,
        width=XB + N + q,
        switching=switching,
        has_d=has_d,
        saturating=bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))),
        k_terms={i: _terms(forcing[0], i, has_d) for i in (2, 3, 4)},
        s_terms={i: _terms(forcing[1], i, has_d) for i in (2, 3, 4)} if switching else {},
        e_terms={i: _terms(forcing[-1], i, has_d) for i in (2, 3, 4)} if has_d else {},
        s_fn=reaching([lp.controller for lp in loops]) if switching else None,
        g=np.array([float(s.law.switching_gain) for s in systems]) if switching else None,
        s_r=np.array([s.s_r for s in systems]) if switching else None,
        d_fn=internal_math(
            loops[0].plant.internal.function, np.array([lp.plant.internal.gain for lp in loops])
        )
        if has_d
        else None,
        lo=lo,
        hi=hi,
        law_r=np.array([s.law.r for s in systems]),
        decay=np.array([s.law.decay for s in systems]),
        decay_rate=decay_rate,
        t0=t0,
        common_decay=bool(np.all(decay_rate == decay_rate[0]) and np.all(t0 == t0[0])),
        scale=scale,
        unit_scale=bool(np.all(scale == 1.0)),
        r3=stage_profile(loops[0].setpoint, t, t_half, t_full),
        w3=stage_profile(loops[0].disturbance, t, t_half, t_full),
        times=(t, t_half, t_full),
        C=np.array([lp.plant.C[0] for lp in loops]),
    )


def _terms(table: np.ndarray, i: int, has_d: bool) -> list[tuple[np.ndarray, int, str]]:
    """The forcing terms of stage i (2..4) of a row (its forcing table) in the single run's
    order: (coefficient, stage, 'u' or 'd') for u_1, d_1, u_2, d_2, ..."""
    out = []
    for jj in range(1, i):
        out.append((table[0, i - 2, jj - 1], jj, "u"))
        if has_d:
            out.append((table[1, i - 2, jj - 1], jj, "d"))
    return out


def block_constants(
    cb: ContinuousBatch, k: int, end: int
) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Per-step constants of steps k..end (inclusive), each (b, N): the stage constants of
    the law's, sigma's and d_int's rows, and w at the three stage times."""
    sl = slice(k, end + 1)
    w3, r3, times, t0, decay_rate = cb.w3, cb.r3, cb.times, cb.t0, cb.decay_rate
    if cb.unit_scale:  # w_i = w: the single runs' values, shared
        w = tuple(w3[i][sl, None] for i in range(3))
    else:
        w = tuple(w3[i][sl, None] * cb.scale[None, :] for i in range(3))
    base = []
    for i in range(3):
        if cb.common_decay:  # one exponential per time, as each member's run computes it
            e = np.exp(-decay_rate[0] * (times[i][sl] - t0[0]))[:, None]
        else:
            e = np.exp(-decay_rate[None, :] * (times[i][sl, None] - t0[None, :]))
        base.append(cb.law_r[None, :] * r3[i][sl, None] + cb.decay[None, :] * e)
    kc = _block_constants(cb.forcing[0], (base[0], base[1], base[2]), w)
    sc: tuple[np.ndarray, ...] = ()
    if cb.switching:
        assert cb.s_r is not None
        sb = [cb.s_r[None, :] * r3[i][sl, None] for i in range(3)]
        sc = _block_constants(cb.forcing[1], (sb[0], sb[1], sb[2]), w)
    ec: tuple[np.ndarray, ...] = ()
    if cb.has_d:
        z = np.zeros((end + 1 - k, cb.size))
        ec = _block_constants(cb.forcing[-1], (z, z, z), w)
    return kc, sc, ec, w


def stage_function(cb: ContinuousBatch) -> tuple[Callable[..., None], np.ndarray, np.ndarray]:
    """``stage(i, jj, row, kc, sc, ec)``: stage i (1..4) of the step from ``row``, the law's value
    into v, u_i = sat(v_i) into the row, d_i into E; returned with the buffers v and E."""
    size, pb = cb.size, cb.pb
    k_terms, s_terms, e_terms = cb.k_terms, cb.s_terms, cb.e_terms
    switching, saturating, has_d = cb.switching, cb.saturating, cb.has_d
    s_fn, g, d_fn, lo, hi = cb.s_fn, cb.g, cb.d_fn, cb.lo, cb.hi
    iS, iE = 4, cb.Q.shape[1] - 4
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

    return stage, v, E


def _general_steps(
    cb: ContinuousBatch,
    R: np.ndarray,
    b: int,
    consts: tuple,
    stage: Callable[..., None],
    v: np.ndarray,
    E: np.ndarray,
    V: np.ndarray | None,
) -> None:
    """Steps 0..b-1 of a block, stage by stage (any law): the four stages, e = w + d_int into
    the rows, then (R1) and the next step's Q X, one gemv per member."""
    kc, sc, ec, (w1, w2, w4) = consts
    W, pb, has_d = cb.W, cb.pb, cb.has_d
    for jj in range(b):
        row = R[jj]
        for i in (1, 2, 3, 4):  # stages at t_k, t_k + h/2 (R2), t_k + h/2 (R3), t_k + h (R4)
            stage(i, jj, row, kc, sc, ec)
            if i == 1 and V is not None:
                V[jj] = v
        if has_d:
            np.add(w1[jj], E[0], out=row[4])
            np.add(w2[jj], E[1], out=row[5])
            np.add(w2[jj], E[2], out=row[6])
            np.add(w4[jj], E[3], out=row[7])
        np.matmul(W, row[:pb].T[:, :, None], out=R[jj + 1, XB:].T[:, :, None])


def _divergence(R: np.ndarray, b: int, k: int, pb: int, alive: np.ndarray, first_bad: np.ndarray) -> None:
    """The first sample of the block whose X is non-finite or beyond the bound, per member
    still alive: into ``first_bad``, and the member no longer ``alive``."""
    ok = np.max(np.abs(R[1 : b + 1, XB:pb]), axis=1) < DIVERGENCE_BOUND
    new = alive & ~ok.all(axis=0)
    if new.any():
        first_bad[new] = k + 1 + np.argmin(ok[:, new], axis=0)
        alive &= ~new


def run_continuous(
    loops: list[ClosedLoop],
    steps: int,
    dt: float,
    t: np.ndarray,
    scale: np.ndarray,
    acc: StreamingIndices,
    alpha_index: int | None,
    keep: bool,
    block: int,
) -> tuple[np.ndarray, list[SimulationResult] | None]:
    """The continuous mode: :func:`~.affine_rk4.simulate_affine` vectorised over the members.

    Returns each member's first diverged sample (steps + 1 when none) and, with ``keep``, the
    records; the indices go into ``acc`` block by block."""
    cb = continuous_setup(loops, dt, t, scale)
    size, pb = cb.size, cb.pb
    first_bad = np.full(size, steps + 1, dtype=np.int64)
    alive = np.ones(size, dtype=bool)
    start_bad = ~(np.max(np.abs(cb.X0), axis=1) < DIVERGENCE_BOUND)
    first_bad[start_bad] = 0
    alive[start_bad] = False
    common_C = bool(np.all(cb.C == cb.C[0]))

    # The rows of the whole run (keep) or of one block, the member axis contiguous.
    R_all = np.zeros((steps + 1 if keep else block + 1, cb.width, size))
    V_all = np.zeros((steps + 1, size)) if keep else None
    R_all[0, XB:pb] = cb.X0.T
    R_all[0, pb:] = bmv(cb.Q, cb.X0).T
    R_all[0][:, start_bad] = 0.0
    k_coef = [[c for c, _, _ in cb.k_terms[i]] for i in (2, 3, 4)]
    stage, v, E = stage_function(cb)

    with np.errstate(all="ignore"):  # past a divergence only; such members are masked
        for k in range(0, steps, block):
            end = min(k + block, steps)
            b = end - k
            R = R_all[k : end + 1] if keep else R_all[: b + 1]
            consts = block_constants(cb, k, end)
            V = V_all[k:end] if V_all is not None else None
            if not cb.has_d:  # e = w is known in advance
                w1, w2, w4 = consts[3]
                R[:b, 4], R[:b, 5], R[:b, 6], R[:b, 7] = w1[:b], w2[:b], w2[:b], w4[:b]
            if cb.fast:
                _fast_steps(R, b, cb.W, pb, k_coef, consts[0], cb.lo, cb.hi, V)
            else:
                _general_steps(cb, R, b, consts, stage, v, E, V)
            _divergence(R, b, k, pb, alive, first_bad)
            _add_block(acc, k, R[:b], cb.C, common_C, XB, alpha_index, first_bad)
            R[b][:, ~alive] = 0.0  # frozen
            if not keep:
                R_all[0] = R_all[b]
        # The last sample: stage 1 only.
        kc, sc, ec, (w1, _, _) = block_constants(cb, steps, steps)
        row = R_all[steps] if keep else R_all[0]
        stage(1, 0, row, kc, sc, ec)
        if V_all is not None:
            V_all[steps] = v
        row[4] = w1[0] + E[0] if cb.has_d else w1[0]
        _add_block(acc, steps, row[None], cb.C, common_C, XB, alpha_index, first_bad)

    if V_all is None:
        return first_bad, None
    return first_bad, _records(cb, t, steps, first_bad, R_all, V_all)


def _records(
    cb: ContinuousBatch,
    t: np.ndarray,
    steps: int,
    first_bad: np.ndarray,
    R_all: np.ndarray,
    V_all: np.ndarray,
) -> list[SimulationResult]:
    """Each member's record, as :func:`~.affine_rk4.simulate_affine` gives it."""
    trajectories = []
    w_all = cb.w3[0][:, None] * cb.scale[None, :]
    for i, (sys, loop) in enumerate(zip(cb.systems, cb.loops, strict=True)):
        m = int(min(first_bad[i], steps + 1))
        diverged_at = float(t[m]) if m <= steps else None
        Ri = np.ascontiguousarray(R_all[:m, :, i])
        trajectories.append(
            trajectory_record(
                sys, loop, t[:m], Ri, V_all[:m, i].copy(), cb.r3[0][:m], w_all[:m, i], diverged_at
            )
        )
    return trajectories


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
    acc: StreamingIndices,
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
