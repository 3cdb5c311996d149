"""Set-point and disturbance profiles built from YAML-style dicts.

Truth used here
---------------
* The definitions: a step switches at t >= time; a pulse is on for start <= t < stop; the
  exp transient is a (t - t0) e^{-(t - t0)/tau}, whose peak a tau / e sits at t0 + tau and whose
  integral over [t0, inf) is a tau^2; an impulse is a pulse of height area/width, so its integral
  is the area; sine is offset + amplitude sin(2 pi f (t - start) + phase); piecewise holds or
  interpolates linearly; sum adds its terms.
* Integrals are checked by the trapezoidal rule on a fine grid (an independent quadrature).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import trapezoid

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.profiles import profile_from_dict


def _sample(spec: object, t: np.ndarray) -> np.ndarray:
    f = profile_from_dict(spec)
    return np.array([f(float(s)) for s in t])


def test_none_number_and_constant() -> None:
    """None is 0, a bare number is that constant, {type: constant} defaults to 0."""
    assert profile_from_dict(None)(3.0) == 0.0
    assert profile_from_dict(2.5)(100.0) == 2.5
    assert profile_from_dict({"type": "constant"})(1.0) == 0.0
    assert profile_from_dict({"type": "constant", "value": -4})(1.0) == -4.0


def test_step() -> None:
    """initial before time, final from time on (inclusive)."""
    f = profile_from_dict({"type": "step", "time": 6.0, "final": 3.0})
    assert (f(5.999), f(6.0), f(50.0)) == (0.0, 3.0, 3.0)
    g = profile_from_dict({"type": "step", "time": 1.0, "final": 0.5, "initial": -1.0})
    assert (g(0.0), g(1.0)) == (-1.0, 0.5)


def test_pulse_is_half_open() -> None:
    """The SLFM's 11 <= t < 12 s window: on at 11, off at 12."""
    f = profile_from_dict({"type": "pulse", "start": 11.0, "stop": 12.0, "amplitude": 0.157})
    assert [f(t) for t in (10.999, 11.0, 11.5, 11.999, 12.0, 13.0)] == [0.0, 0.157, 0.157, 0.157, 0.0, 0.0]


def test_exp_transient_peak_and_integral() -> None:
    """Example 2's 5 (t - 5) e^{-(t - 5)/2}: zero before 5 s, peak 10/e at 7 s, area 5 * 2^2 = 20."""
    spec = {"type": "exp_transient", "start": 5.0, "amplitude": 5.0, "time_constant": 2.0}
    f = profile_from_dict(spec)
    assert f(4.9) == 0.0 and f(5.0) == 0.0
    assert f(7.0) == pytest.approx(10.0 / np.e, rel=1e-14)
    t = np.linspace(5.0, 80.0, 300001)
    w = _sample(spec, t)
    assert t[np.argmax(w)] == pytest.approx(7.0, abs=1e-3)
    assert trapezoid(w, t) == pytest.approx(20.0, rel=1e-6)


@pytest.mark.parametrize("width", [0.01, 0.2])
def test_impulse_has_the_requested_area(width: float) -> None:
    """An impulse of area 0.3 at t = 35 s: height area/width on [35, 35 + width)."""
    spec = {"type": "impulse", "time": 35.0, "area": 0.3, "width": width}
    f = profile_from_dict(spec)
    assert f(35.0) == pytest.approx(0.3 / width)
    assert f(35.0 + width) == 0.0 and f(34.999) == 0.0
    t = np.linspace(34.0, 36.0, 400001)
    assert trapezoid(_sample(spec, t), t) == pytest.approx(0.3, rel=1e-3)


def test_impulse_default_width() -> None:
    """Default width 0.01 s."""
    f = profile_from_dict({"type": "impulse", "time": 1.0, "area": 2.0})
    assert f(1.005) == pytest.approx(200.0)
    assert f(1.0101) == 0.0


def test_staircase() -> None:
    """Multilevel set points held from each time on; before the first time the first level."""
    f = profile_from_dict({"type": "staircase", "times": [0.0, 10.0, 20.0], "levels": [0.2, 0.5, -0.1]})
    assert [f(t) for t in (-1.0, 0.0, 9.99, 10.0, 19.0, 20.0, 99.0)] == [0.2, 0.2, 0.2, 0.5, 0.5, -0.1, -0.1]


def test_piecewise_linear_and_hold() -> None:
    """Linear interpolation between knots (clamped outside); hold is a zero-order hold."""
    lin = profile_from_dict(
        {"type": "piecewise", "times": [0.0, 2.0, 4.0], "values": [0.0, 1.0, -1.0], "interpolation": "linear"}
    )
    assert [lin(t) for t in (-1.0, 0.5, 2.0, 3.0, 9.0)] == pytest.approx([0.0, 0.25, 1.0, 0.0, -1.0])
    hold = profile_from_dict({"type": "piecewise", "times": [0.0, 2.0, 4.0], "values": [0.0, 1.0, -1.0]})
    assert [hold(t) for t in (0.5, 2.0, 3.9, 4.0)] == [0.0, 1.0, 1.0, -1.0]


def test_sine() -> None:
    """offset + amplitude sin(2 pi f (t - start) + phase) from start on, offset before."""
    spec = {"type": "sine", "amplitude": 2.0, "frequency": 0.5, "offset": 1.0, "phase": 0.3, "start": 1.0}
    f = profile_from_dict(spec)
    assert f(0.5) == 1.0
    for t in (1.0, 1.7, 4.2):
        assert f(t) == pytest.approx(1.0 + 2.0 * np.sin(np.pi * (t - 1.0) + 0.3), rel=1e-14)
    # One full period averages to the offset.
    tt = np.linspace(1.0, 3.0, 20001)
    assert trapezoid(_sample(spec, tt), tt) / 2.0 == pytest.approx(1.0, abs=1e-8)


def test_sum_adds_terms() -> None:
    """A step plus a pulse plus a constant, nested specs included."""
    f = profile_from_dict(
        {
            "type": "sum",
            "terms": [
                {"type": "step", "time": 1.0, "final": 2.0},
                {"type": "pulse", "start": 1.5, "stop": 2.0, "amplitude": 10.0},
                0.5,
            ],
        }
    )
    assert [f(t) for t in (0.0, 1.0, 1.5, 2.0)] == [0.5, 2.5, 12.5, 2.5]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"type": "ramp"}, r"type: unknown 'ramp'"),
        ({"final": 1.0}, r"type: unknown None"),
        ("big", "expected a mapping"),
        (True, "expected a mapping"),
        ({"type": "step", "time": 1.0}, r"final: missing"),
        ({"type": "step", "time": 1.0, "final": 2.0, "height": 3.0}, r"unknown field\(s\) \['height'\]"),
        ({"type": "step", "time": "soon", "final": 2.0}, r"time: expected a number"),
        ({"type": "step", "time": float("nan"), "final": 2.0}, r"time: must be finite"),
        ({"type": "pulse", "start": 2.0, "stop": 1.0, "amplitude": 1.0}, r"stop: must be after start"),
        ({"type": "impulse", "time": 1.0, "area": 1.0, "width": 0.0}, r"width: must be positive"),
        ({"type": "exp_transient", "start": 0.0, "amplitude": 1.0, "time_constant": -2.0}, "time_constant"),
        ({"type": "staircase", "times": [0.0, 1.0], "levels": [1.0]}, "differ in length"),
        ({"type": "staircase", "times": [1.0, 1.0], "levels": [1.0, 2.0]}, "strictly increasing"),
        ({"type": "staircase", "times": [], "levels": []}, "non-empty list"),
        ({"type": "piecewise", "times": [0.0, 1.0], "values": [1.0, "x"]}, r"values\[1\]"),
        ({"type": "piecewise", "times": [0.0], "values": [1.0], "interpolation": "cubic"}, "interpolation"),
        ({"type": "sum", "terms": []}, r"terms: expected a non-empty list"),
        ({"type": "sum", "terms": [{"type": "step"}]}, r"terms\[0\]\.time: missing"),
    ],
)
def test_bad_profiles_name_the_field(spec: object, match: str) -> None:
    """Unknown types, unknown/missing/non-numeric fields, inconsistent series: one clear error."""
    with pytest.raises(ConfigurationError, match=match):
        profile_from_dict(spec, "disturbance")


# ---------------------------------------------------------------- excitation: chirp, prbs
@pytest.mark.parametrize("sweep", ["linear", "logarithmic"])
def test_chirp_instantaneous_frequency_sweeps_between_its_ends(sweep: str) -> None:
    """The zero crossings of the chirp give its instantaneous frequency (half a period between
    crossings), independently of the phase formula: it must follow f0 -> f1 as the sweep says."""
    f0, f1, T, start = 0.5, 8.0, 20.0, 1.0
    spec = {"type": "chirp", "amplitude": 0.3, "start_frequency": f0, "end_frequency": f1}
    spec |= {"duration": T, "sweep": sweep, "offset": 0.1, "start": start}
    t = np.arange(0.0, start + T + 1.0, 1e-4)
    r = _sample(spec, t)
    assert r[t < start] == pytest.approx(0.1) and r[t >= start + T] == pytest.approx(0.1)
    inside = (t >= start) & (t < start + T)
    assert np.max(np.abs(r[inside] - 0.1)) == pytest.approx(0.3, rel=1e-3)
    s = t[inside] - start
    v = r[inside] - 0.1
    crossings = s[1:][np.sign(v[1:]) != np.sign(v[:-1])]
    mid = 0.5 * (crossings[1:] + crossings[:-1])
    measured = 0.5 / np.diff(crossings)
    expected = f0 + (f1 - f0) * mid / T if sweep == "linear" else f0 * (f1 / f0) ** (mid / T)
    np.testing.assert_allclose(measured, expected, rtol=0.02)


def test_chirp_refuses_a_logarithmic_sweep_through_zero_and_unknown_sweeps() -> None:
    base = {"type": "chirp", "amplitude": 1.0, "start_frequency": 0.0, "end_frequency": 5.0, "duration": 1}
    with pytest.raises(ConfigurationError, match="logarithmic sweep needs positive"):
        profile_from_dict(base)
    assert profile_from_dict({**base, "sweep": "linear"})(0.0) == 0.0
    with pytest.raises(ConfigurationError, match="sweep: unknown 'cubic'"):
        profile_from_dict({**base, "sweep": "cubic"})
    with pytest.raises(ConfigurationError, match="duration: must be positive"):
        profile_from_dict({**base, "sweep": "linear", "duration": 0})


def test_prbs_is_a_maximum_length_sequence_held_bit_by_bit() -> None:
    """One period of an n-bit m-sequence (2^n - 1 bits) has 2^(n-1) ones and a two-valued
    periodic autocorrelation (N at lag 0, -1 elsewhere): checked on the signal sampled mid-bit."""
    n, bit = 7, 0.05
    length = 2**n - 1
    spec = {"type": "prbs", "amplitude": 0.2, "bit_time": bit, "length": length, "seed": 3, "offset": 0.5}
    f = profile_from_dict(spec)
    levels = np.array([f((i + 0.5) * bit) for i in range(length)]) - 0.5
    assert set(np.round(levels, 12)) == {-0.2, 0.2}
    b = np.sign(levels)
    assert np.count_nonzero(b > 0) == 2 ** (n - 1)
    corr = [np.dot(b, np.roll(b, k)) for k in range(length)]
    assert corr[0] == length and set(corr[1:]) == {-1}
    # Held over each bit, switching exactly at whole bits; the offset before and after.
    assert f(3 * bit) == f(3.999 * bit) == levels[3] + 0.5
    assert f(-0.01) == f(length * bit) == 0.5
    other = profile_from_dict({**spec, "seed": 4})
    assert [other((i + 0.5) * bit) for i in range(length)] != list(levels + 0.5)


def test_prbs_refuses_bad_lengths_and_bit_times() -> None:
    spec = {"type": "prbs", "amplitude": 0.2, "bit_time": 0.05, "length": 100}
    with pytest.raises(ConfigurationError, match="length: expected an integer >= 2"):
        profile_from_dict({**spec, "length": 1.5})
    with pytest.raises(ConfigurationError, match="bit_time: must be positive"):
        profile_from_dict({**spec, "bit_time": 0})
    with pytest.raises(ConfigurationError, match="unknown field"):
        profile_from_dict({**spec, "frequency": 3})
