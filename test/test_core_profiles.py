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
