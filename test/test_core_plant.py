"""Plant models (eq. 1, 31-32, 36, 42) and the Quanser physical-constant SLFM model.

Truth used here
---------------
* The state equations as printed in the paper, e.g. Example 1: x1' = x2 + exp(x1) + w,
  x2' = -2 x1 - x2 + u, evaluated at chosen points.
* The SLFM model built from the SRV02 + flexgauge constants must reproduce eq. 42's printed
  matrices to the 3 significant digits the constants carry; structural zeros exactly zero.
* Physical limits: the motor torque constant times the gear chain is positive, so the input
  pushes theta'' up and alpha'' down by the same amount (Bu = b [0, 0, 1, -1]).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.errors import ConfigurationError


def _half_unit_in_third_digit(v: float) -> float:
    """Half a unit in the 3rd significant digit of v: agreement to 3 figures means |a - b| below it.

    (Rounding both numbers is not used: 72.4593 and 72.45 agree to 3 figures but round to
    72.5 and 72.4.)
    """
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(v))) - 2)


def test_slfm_from_constants_reproduces_eq42_to_three_digits() -> None:
    """Every entry of A and Bu agrees to 3 significant figures; zeros are exactly zero."""
    ref, phys = plants.slfm(), plants.slfm_from_constants()
    for name in ("A", "Bu", "Bf", "C"):
        a, b = getattr(ref, name), getattr(phys, name)
        assert a.shape == b.shape
        np.testing.assert_array_equal(a == 0, b == 0)
        nz = a != 0
        for ref_v, phys_v in zip(a[nz], b[nz], strict=True):
            assert abs(phys_v - ref_v) < _half_unit_in_third_digit(ref_v), (name, ref_v, phys_v)
        np.testing.assert_array_less(np.abs(b[nz] - a[nz]) / np.abs(a[nz]), 5e-3)


def test_slfm_constants_physics() -> None:
    """Back-EMF adds damping (a33 < -Beq/Jeq), a43 = -a33, a42 = -Ks (1/Jeq + 1/Jl)."""
    k = plants.QuanserFlexLinkConstants()
    A = plants.slfm_from_constants(k).A
    assert A[2, 2] < -k.Beq / k.Jeq
    assert A[3, 2] == -A[2, 2]
    assert A[2, 1] == pytest.approx(k.Ks / k.Jeq)
    assert A[3, 1] == pytest.approx(-k.Ks * (1 / k.Jeq + 1 / k.Jl))
    Bu = plants.slfm_from_constants(k).Bu[:, 0]
    assert Bu[2] > 0 and Bu[3] == -Bu[2]


@pytest.mark.parametrize("field", ["Rm", "Kg", "Jeq", "Ks"])
def test_slfm_constants_must_be_positive(field: str) -> None:
    """A non-positive physical constant is refused, naming it."""
    k = plants.QuanserFlexLinkConstants(**{field: 0.0})
    with pytest.raises(ConfigurationError, match=rf"constants\.{field}"):
        plants.slfm_from_constants(k)


def test_example1_derivative_matches_eq31() -> None:
    """x' at x = [0.3, -0.7], u = 2, w = 0.5 written out by hand."""
    p = plants.example1()
    x = np.array([0.3, -0.7])
    want = [-0.7 + np.exp(0.3) + 0.5, -2 * 0.3 + 0.7 + 2.0]
    np.testing.assert_allclose(p.derivative(x, 2.0, 0.5), want, rtol=1e-14)
    assert p.disturbance(x, 0.5) == pytest.approx(np.exp(0.3) + 0.5)
    assert p.output(x) == 0.3


def test_example2_derivative_matches_eq36() -> None:
    """d = tanh(x3) + w enters x3' only; y = 0.25 x2 + 0.75 x3."""
    p = plants.example2()
    x = np.array([0.1, -0.2, 0.4])
    d = np.tanh(0.4) + 1.0
    want = [3 * 0.1 - 1.5 * -0.2 + 0.5 * 0.4 + 2 * 0.5, 2 * 0.1, -0.2 + d]
    np.testing.assert_allclose(p.derivative(x, 0.5, 1.0), want, rtol=1e-14)
    assert p.output(x) == pytest.approx(0.25 * -0.2 + 0.75 * 0.4)


def test_slfm_preset_state_names_and_channels() -> None:
    """x = [theta, alpha, theta', alpha'], y = theta, d on theta' (Bf = e3), no internal term."""
    p = plants.slfm()
    assert p.state_names == ("theta", "alpha", "theta_dot", "alpha_dot")
    np.testing.assert_array_equal(p.Bf[:, 0], [0, 0, 1, 0])
    np.testing.assert_array_equal(p.C[0], [1, 0, 0, 0])
    assert p.disturbance(np.full(4, 10.0), 0.25) == 0.25


def test_open_loop_poles_example2_triple_at_one() -> None:
    """det(sI - A) = (s - 1)^3 for Example 2 (derived with its transfer functions)."""
    np.testing.assert_allclose(np.poly(plants.example2().A), [1.0, -3.0, 3.0, -1.0], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A": [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]}, r"plant\.A: must be square"),
        ({"A": [[0.0, np.nan], [1.0, 2.0]]}, r"plant\.A: contains non-finite"),
        ({"A": [[0.0, 1.0], [2.0]]}, r"plant\.A: not a numeric matrix"),
        ({"Bu": [0.0, 1.0, 2.0]}, r"plant\.Bu: expected shape"),
        ({"Bu": [0.0, np.inf]}, r"plant\.Bu: contains non-finite"),
        ({"Bf": [[1.0, 0.0], [0.0, 1.0]]}, r"plant\.Bf: expected shape"),
        ({"C": [1.0, 0.0, 0.0]}, r"plant\.C: expected shape"),
        ({"C": ["a", 0.0]}, r"plant\.C: not a numeric matrix"),
        ({"state_names": ("a",)}, r"plant\.state_names"),
    ],
)
def test_bad_plant_matrices_name_the_field(kwargs: dict[str, object], match: str) -> None:
    """Wrong shapes, non-finite or non-numeric entries raise one ConfigurationError naming the matrix."""
    args: dict[str, object] = {
        "A": [[0.0, 1.0], [-2.0, -1.0]],
        "Bu": [0.0, 1.0],
        "Bf": [1.0, 0.0],
        "C": [1.0, 0.0],
    }
    args.update(kwargs)
    with pytest.raises(ConfigurationError, match=match):
        plants.LinearPlant(**args)  # type: ignore[arg-type]


def test_internal_disturbance_validation() -> None:
    """Unknown function or an index outside the state raises, naming internal_disturbance."""
    with pytest.raises(ConfigurationError, match=r"internal_disturbance\.function"):
        plants.InternalDisturbance("cosh")
    with pytest.raises(ConfigurationError, match=r"internal_disturbance\.state"):
        plants.LinearPlant(
            [[0.0, 1.0], [-2.0, -1.0]],
            [0.0, 1.0],
            [1.0, 0.0],
            [1.0, 0.0],
            internal=plants.InternalDisturbance("exp", 2),
        )
    d = plants.InternalDisturbance("sin", 1, gain=3.0)
    assert d(np.array([0.0, np.pi / 2])) == pytest.approx(3.0)


@pytest.mark.parametrize(("lower", "upper"), [(1.0, 1.0), (2.0, -2.0), (np.nan, 1.0)])
def test_bad_saturation(lower: float, upper: float) -> None:
    """lower < upper is required."""
    with pytest.raises(ConfigurationError, match="saturation"):
        plants.Saturation(lower, upper)


def test_unknown_preset() -> None:
    """An unknown preset name lists the known ones."""
    with pytest.raises(ConfigurationError, match=r"plant\.preset: unknown 'example3'.*example1"):
        plants.preset("example3")


def test_internal_terms_past_the_float_range_are_silent() -> None:
    """exp beyond the float range gives inf, sin(inf) nan, and the derivative of such a state
    holds inf/nan, all without a numpy warning (the simulation's divergence check stops there).
    Values in range are numpy's own."""
    p = plants.example1()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert p.disturbance(np.array([800.0, 0.0]), 0.0) == np.inf
        assert p.disturbance(np.array([2.0, 0.0]), 0.5) == float(np.exp(2.0)) + 0.5
        assert np.isnan(plants.InternalDisturbance("sin", 0)(np.array([np.inf])))
        assert not np.all(np.isfinite(p.derivative(np.array([800.0, 0.0]), 0.0, 0.0)))
        assert not np.all(np.isfinite(p.derivative(np.array([np.inf, 1.0]), 0.0, 0.0)))
