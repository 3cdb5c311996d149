"""Performance indices of the paper's tables and step-response figures.

IAE = int |e| dt, ISE = int e^2 dt, ITAE = int t |e| dt, ITSE = int t e^2 dt with e = y - r, and
the control effort int t |u| dt of the applied u ("Control Efforts (u) in ITAE"). Integrals use
the trapezoidal rule on the recorded samples.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import trapezoid

INDEX_NAMES = ("IAE", "ISE", "ITAE", "ITSE", "control_ITAE")


def _trapezoid(f: np.ndarray, t: np.ndarray) -> float:
    return float(trapezoid(f, t)) if len(t) > 1 else 0.0


def performance_indices(t: np.ndarray, e: np.ndarray, u: np.ndarray) -> dict[str, float]:
    """The paper's five indices of error ``e`` and applied input ``u`` sampled at times ``t``."""
    t, e, u = (np.asarray(a, dtype=float) for a in (t, e, u))
    tau = t - t[0]
    return {
        "IAE": _trapezoid(np.abs(e), t),
        "ISE": _trapezoid(e * e, t),
        "ITAE": _trapezoid(tau * np.abs(e), t),
        "ITSE": _trapezoid(tau * e * e, t),
        "control_ITAE": _trapezoid(tau * np.abs(u), t),
    }


def overshoot(t: np.ndarray, y: np.ndarray, r_final: float, y0: float) -> float:
    """Percent overshoot of y past ``r_final`` in the direction of the step from ``y0``.

    Zero when y never crosses the final value; nan when the step has no size.
    """
    size = r_final - y0
    if abs(size) < 1e-12:
        return float("nan")
    excess = (np.asarray(y) - r_final) * np.sign(size)
    return float(max(0.0, np.max(excess)) / abs(size) * 100.0)


def settling_time(t: np.ndarray, y: np.ndarray, r_final: float, y0: float, band: float = 0.02) -> float:
    """First time after which |y - r_final| stays within ``band`` of the step size |r_final - y0|.

    For a regulation run (r_final = y0) the band is taken relative to the largest |y - r_final|.
    Returns nan when y is still outside the band at the end.
    """
    t, y = np.asarray(t), np.asarray(y)
    err = np.abs(y - r_final)
    size = abs(r_final - y0)
    scale = size if size > 1e-12 else float(np.max(err))
    if scale <= 0:
        return float(t[0])
    outside = np.nonzero(err > band * scale)[0]
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    if last == len(t) - 1:
        return float("nan")
    return float(t[last + 1] - t[0])


#: "Settled" needs the band throughout this final fraction of the pre-disturbance window.
SETTLED_HOLD_FRACTION = 0.25


def settled(
    t: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    transient_end: float | None = None,
    band: float = 0.02,
    hold_fraction: float = SETTLED_HOLD_FRACTION,
) -> bool:
    """Whether a run settled: y in the band throughout the final part of the step's window and
    at the end of the run, so that no limit cycle can count.

    The window is t < ``transient_end`` (the step before a disturbance; default the whole run),
    its final part its last ``hold_fraction`` of samples (at least one). The band is
    :func:`settling_time`'s: ``band`` times the step size |r_final - y0| (r_final the set point
    at the window's last sample), or, for a regulation run, times the largest |y - r_final| in the
    window. At the end the error is |y - r| at the last sample, against the same band.
    """
    t, y, r = (np.asarray(a, dtype=float) for a in (t, y, r))
    window = t < transient_end if transient_end is not None else np.ones(len(t), bool)
    w = int(np.count_nonzero(window))
    if w == 0 or not np.all(np.isfinite(y)):
        return False
    r_final = float(r[w - 1])
    err = np.abs(y[:w] - r_final)
    size = abs(r_final - float(y[0]))
    scale = size if size > 1e-12 else float(np.max(err))
    hold = max(1, round(hold_fraction * w))
    limit = band * scale
    return bool(np.all(err[w - hold :] <= limit) and abs(y[-1] - r[-1]) <= limit)
