"""Performance indices, overshoot and settling time on signals with closed-form answers.

Truth used here
---------------
* For e(t) = e^{-t} on [0, T]: IAE = 1 - e^{-T}, ISE = (1 - e^{-2T})/2,
  ITAE = 1 - (1 + T) e^{-T}, ITSE = [1 - (1 + 2T) e^{-2T}]/4; for u = c: control ITAE = |c| T^2/2.
  The trapezoidal rule on 20001 samples errs by h^2 |f'(T) - f'(0)|/12 ~ 1e-8 here.
* The underdamped second-order step response y = 1 - e^{-zeta w t}(cos wd t + zeta/sqrt(1 - zeta^2)
  sin wd t): overshoot 100 exp(-pi zeta / sqrt(1 - zeta^2)) %; the error extrema sit at
  t_k = k pi / wd with |e(t_k)| = e^{-zeta w t_k}, so the 2 % settling time is the root of
  |e(t)| = 0.02 between the last extremum above the band and the next zero crossing
  (found independently with scipy.optimize.brentq).
* First-order response y = 1 - e^{-t/tau}: no overshoot, 2 % settling time tau ln 50.
* "Settled" (in the band throughout the window's last quarter and at the end): the first-order
  response enters the band at tau ln 50, so it is settled exactly when that is before 3/4 of
  the window; a limit cycle 1 + 0.5 sin(2 pi t) is in the band near each zero crossing only.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from egeso_smc_ros.core.metrics import (
    INDEX_NAMES,
    overshoot,
    performance_indices,
    settled,
    settling_time,
)

T = 5.0
t = np.linspace(0.0, T, 20001)


def test_indices_of_a_decaying_exponential() -> None:
    """e = e^{-t}, u = 2: all five indices against their integrals."""
    idx = performance_indices(t, np.exp(-t), 2.0 * np.ones_like(t))
    assert set(idx) == set(INDEX_NAMES)
    assert idx["IAE"] == pytest.approx(1 - np.exp(-T), rel=1e-7)
    assert idx["ISE"] == pytest.approx((1 - np.exp(-2 * T)) / 2, rel=1e-7)
    assert idx["ITAE"] == pytest.approx(1 - (1 + T) * np.exp(-T), rel=1e-7)
    assert idx["ITSE"] == pytest.approx((1 - (1 + 2 * T) * np.exp(-2 * T)) / 4, rel=1e-7)
    assert idx["control_ITAE"] == pytest.approx(2.0 * T**2 / 2, rel=1e-10)


def test_indices_use_absolute_values_and_relative_time() -> None:
    """A negative error and a negative u give the same absolute indices; a run starting at
    t0 = 3 s weighs by t - t0 (the paper's runs start at 0)."""
    ref = performance_indices(t, np.exp(-t), 2.0 * np.ones_like(t))
    neg = performance_indices(t, -np.exp(-t), -2.0 * np.ones_like(t))
    shifted = performance_indices(t + 3.0, np.exp(-t), 2.0 * np.ones_like(t))
    for key in INDEX_NAMES:
        assert neg[key] == pytest.approx(ref[key], rel=1e-12)
        assert shifted[key] == pytest.approx(ref[key], rel=1e-9)


def test_indices_of_a_sine_error() -> None:
    """e = sin(t) over one period: IAE = 4, ISE = pi, ITAE = 4 pi (by parts, |sin| symmetry)."""
    tt = np.linspace(0.0, 2 * np.pi, 40001)
    idx = performance_indices(tt, np.sin(tt), np.zeros_like(tt))
    assert idx["IAE"] == pytest.approx(4.0, rel=1e-7)
    assert idx["ISE"] == pytest.approx(np.pi, rel=1e-7)
    assert idx["ITAE"] == pytest.approx(4 * np.pi, rel=1e-7)
    assert idx["control_ITAE"] == 0.0


def test_single_sample_has_zero_integrals() -> None:
    """A one-sample record integrates to zero rather than failing."""
    idx = performance_indices(np.array([0.0]), np.array([1.0]), np.array([1.0]))
    assert all(v == 0.0 for v in idx.values())


def _second_order(zeta: float, wn: float, tt: np.ndarray) -> np.ndarray:
    wd = wn * np.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * tt))


@pytest.mark.parametrize(("zeta", "wn"), [(0.2, 3.0), (0.5, 2.0), (0.7, 5.0)])
def test_second_order_overshoot(zeta: float, wn: float) -> None:
    """Percent overshoot = 100 exp(-pi zeta / sqrt(1 - zeta^2))."""
    tt = np.linspace(0.0, 20.0, 200001)
    y = _second_order(zeta, wn, tt)
    assert overshoot(tt, y, 1.0, 0.0) == pytest.approx(
        100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=1e-6
    )
    # Same response for a downward step from 2 to 1: same overshoot.
    assert overshoot(tt, 2.0 - y, 1.0, 2.0) == pytest.approx(overshoot(tt, y, 1.0, 0.0), rel=1e-12)


@pytest.mark.parametrize(("zeta", "wn"), [(0.2, 3.0), (0.5, 2.0), (0.7, 5.0)])
def test_second_order_settling_time(zeta: float, wn: float) -> None:
    """2 % settling time within one sample of the exact last band crossing."""
    dt = 1e-4
    tt = np.arange(0.0, 20.0 + dt / 2, dt)
    y = _second_order(zeta, wn, tt)
    wd = wn * np.sqrt(1 - zeta**2)
    phi = np.arctan(zeta / np.sqrt(1 - zeta**2))
    k = int(np.floor(np.log(1 / 0.02) * wd / (zeta * wn * np.pi)))  # last extremum above the band
    t_k = k * np.pi / wd
    t_zero = (k * np.pi + np.pi / 2 + phi) / wd
    assert np.exp(-zeta * wn * t_k) > 0.02
    exact = scipy.optimize.brentq(
        lambda s: abs(1 - _second_order(zeta, wn, np.array([s]))[0]) - 0.02, t_k, t_zero
    )
    assert settling_time(tt, y, 1.0, 0.0) == pytest.approx(exact, abs=2 * dt)


def test_first_order_response() -> None:
    """y = 1 - e^{-t/tau}: no overshoot and settling time tau ln 50."""
    tau, dt = 0.4, 1e-4
    tt = np.arange(0.0, 5.0 + dt / 2, dt)
    y = 1 - np.exp(-tt / tau)
    assert overshoot(tt, y, 1.0, 0.0) == 0.0
    assert settling_time(tt, y, 1.0, 0.0) == pytest.approx(tau * np.log(50.0), abs=2 * dt)
    assert settling_time(tt, y, 1.0, 0.0, band=0.05) == pytest.approx(tau * np.log(20.0), abs=2 * dt)


def test_not_settled_and_degenerate_steps() -> None:
    """Still outside the band at the end -> nan; a step of zero size has no overshoot (nan)."""
    tt = np.linspace(0.0, 1.0, 1001)
    y = 1 - np.exp(-tt)  # 37 % short of the target at t = 1
    assert np.isnan(settling_time(tt, y, 1.0, 0.0))
    assert np.isnan(overshoot(tt, y, 0.0, 0.0))


def test_regulation_settling_band_is_relative_to_the_peak() -> None:
    """Regulation (r_final = y0 = 0): y = t e^{1 - t} peaks at 1; the 2 % band is 0.02 of that
    peak, reached on the decaying side at the root of t e^{1 - t} = 0.02 with t > 1."""
    dt = 1e-4
    tt = np.arange(0.0, 12.0 + dt / 2, dt)
    y = tt * np.exp(1 - tt)
    exact = scipy.optimize.brentq(lambda s: s * np.exp(1 - s) - 0.02, 1.0, 12.0)
    assert settling_time(tt, y, 0.0, 0.0) == pytest.approx(exact, abs=2 * dt)


def test_settled_is_the_band_throughout_the_last_quarter_and_at_the_end() -> None:
    dt = 1e-3
    tt = np.arange(0.0, 14.0 + dt / 2, dt)
    r = np.ones_like(tt)
    window = 11.0  # transient_end: the window is t < 11, 11000 samples, its last quarter 2750
    entry = window * 0.75  # 8.25 s: settled iff tau ln 50 is before the hold starts
    for tau, want in ((entry / np.log(50.0) * 0.99, True), (entry / np.log(50.0) * 1.01, False)):
        assert settled(tt, 1 - np.exp(-tt / tau), r, window) is want
    # A limit cycle crossing r at the window's last sample: settling_time finds a "settling" ...
    cycle = 1 + 0.5 * np.sin(2 * np.pi * (tt - window + dt))
    w = tt < window
    assert abs(cycle[w][-1] - 1) < 0.02 and np.isfinite(settling_time(tt[w], cycle[w], 1.0, 0.0))
    assert not settled(tt, cycle, r, window)  # ... settled does not
    # Settled before the disturbance but never back in the band after it: not settled.
    y = 1 - np.exp(-tt / 0.2) + np.where(tt >= window, 0.1, 0.0)
    assert not settled(tt, y, r, window)
    assert settled(tt, y, r + np.where(tt >= window, 0.1, 0.0), window)  # the end is judged against r
    assert settled(tt, 1 - np.exp(-tt / 0.2), r)  # no window: the whole run
    assert not settled(tt, np.where(tt > 5, np.nan, 1.0), r, window)  # a diverged run
