"""The batch's indices, accumulated block by block while it runs (O(N x block) memory).

The integrals are those of :func:`~.metrics.performance_indices`; overshoot and settling time
are the definitions of :func:`~.metrics.overshoot` and :func:`~.metrics.settling_time` taken in
streaming form (a running maximum / minimum of y, the last sample outside the band);
:meth:`StreamingIndices.settled` is :func:`~.metrics.settled`.
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from .errors import ConfigurationError
from .metrics import INDEX_NAMES, SETTLED_HOLD_FRACTION, settling_time

#: The settling band of :func:`~.metrics.settling_time` (its default).
SETTLING_BAND: float = inspect.signature(settling_time).parameters["band"].default


class StreamingIndices:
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
        complete = bool(np.all(first_bad > k0 + b))  # no member records its last sample here
        valid = None if complete else (k0 + np.arange(b))[:, None] < first_bad[None, :]
        au = self._integrals(k0, e, np.abs(u), valid, first_bad)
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
            self._step_window(k0, y[:w], None if complete else valid[:w])

    def _integrals(
        self, k0: int, e: np.ndarray, au: np.ndarray, valid: np.ndarray | None, first_bad: np.ndarray
    ) -> np.ndarray:
        """The five trapezoid sums of the block's error ``e`` and |u| ``au`` (b, N); ``valid``:
        which samples the members recorded (``None``: all). Returns |u| masked by ``valid``."""
        b = len(e)
        sl = slice(k0, k0 + b)
        ae = np.abs(e)
        e2 = e * e
        c, ct = self.c[sl], self.ct[sl]
        if valid is not None:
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
        return au

    def _step_window(self, k0: int, yw: np.ndarray, vw: np.ndarray | None) -> None:
        """Overshoot and settling time: the running maximum / minimum of y and the last sample
        outside the band, over the block's samples ``yw`` (w, N) in the window t < transient_end."""
        w = len(yw)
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
        """The indices per member (:data:`~.batch.BATCH_INDEX_NAMES`); NaN where undefined."""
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
