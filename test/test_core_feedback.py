"""Kf of eq. 3, the set-point gain Kr and the reference state, checked by hand and by simulation.

Truth used here
---------------
* Hand algebra for Example 1 with Kx = [-4, -4]: A-bar = [[0, 1], [-6, -5]],
  A-bar^-1 = [[-5/6, -1/6], [1, 0]], so C A-bar^-1 Bu = -1/6, C A-bar^-1 Bf = -5/6,
  Kf = -(-5/6)/(-1/6) = -5 and Kr = 6.
* Hand algebra for Example 2 with Kx = [-9, -18, -31.5]: C (sI - A-bar)^-1 Bu = (s + 3)/(s + 5)^3
  and C (sI - A-bar)^-1 Bf = (0.75 s^2 + 11.25 s + 25)/(s + 5)^3, so the DC gains are 3/125
  and 25/125; since C A-bar^-1 B = -G(0), Kf = -G_f(0)/G_u(0) = -25/3 and
  Kr = 1/G_u(0) = 125/3.
* Physics of a linear loop: with a constant disturbance the GESO estimate converges to d and
  u = Kx x-hat + Kf d-hat + Kr r drives y to r exactly (integral-free offset removal), which a
  long simulation shows; with a ramp disturbance only the EGESO (k_d = 1) estimate converges,
  so EGESOBC keeps y -> r while GESOBC is left with an offset.
* Equilibria solved by hand: x_ref = [1, 0] (Example 1), [0, 0, 4/3] (Example 2), e1 (SLFM).
"""

from __future__ import annotations

import numpy as np
import pytest

from egeso_smc_ros.core import plant as plants
from egeso_smc_ros.core.compensator import synthesize_compensator
from egeso_smc_ros.core.controllers import EGESOBC, GESOBC
from egeso_smc_ros.core.errors import DesignError
from egeso_smc_ros.core.feedback import (
    closed_loop_matrix,
    disturbance_compensation_gain,
    reference_state,
    setpoint_gain,
)
from egeso_smc_ros.core.observer import ExtendedStateObserver
from egeso_smc_ros.core.profiles import Constant, Piecewise
from egeso_smc_ros.core.simulation import ClosedLoop, simulate

KX1 = np.array([-4.0, -4.0])
KX2 = np.array([-9.0, -18.0, -31.5])


def _linear(p: plants.LinearPlant) -> plants.LinearPlant:
    """The plant with its internal nonlinear disturbance removed (d = w)."""
    return plants.LinearPlant(p.A, p.Bu, p.Bf, p.C, name=f"{p.name}_linear")


def test_example1_closed_loop_matrix() -> None:
    """A + Bu Kx = [[0, 1], [-6, -5]] for Kx = [-4, -4]."""
    np.testing.assert_array_equal(closed_loop_matrix(plants.example1(), KX1), [[0.0, 1.0], [-6.0, -5.0]])


def test_closed_loop_matrix_refuses_non_hurwitz() -> None:
    """Kx = 0 leaves Example 2 open-loop unstable (triple pole at +1)."""
    with pytest.raises(DesignError, match=r"controller\.state_feedback"):
        closed_loop_matrix(plants.example2(), np.zeros(3))


@pytest.mark.parametrize(
    ("name", "Kx", "Kf", "Kr"),
    [("example1", KX1, -5.0, 6.0), ("example2", KX2, -25.0 / 3.0, 125.0 / 3.0)],
)
def test_kf_and_kr_closed_form(name: str, Kx: np.ndarray, Kf: float, Kr: float) -> None:
    """Kf (eq. 3) and Kr equal the hand-derived DC-gain ratios."""
    p = plants.preset(name)
    assert disturbance_compensation_gain(p, Kx) == pytest.approx(Kf, rel=1e-12)
    assert setpoint_gain(p, Kx) == pytest.approx(Kr, rel=1e-12)


def test_zero_at_origin_cannot_be_regulated() -> None:
    """C A-bar^-1 Bu = 0 when (A, Bu, C) has a zero at s = 0: a design error, not a huge gain."""
    plant = plants.LinearPlant([[0.0, 1.0], [-2.0, -3.0]], [[0.0], [1.0]], [[1.0], [0.0]], [[0.0, 1.0]])
    with pytest.raises(DesignError, match="C A-bar"):
        disturbance_compensation_gain(plant, [0.0, 0.0])
    with pytest.raises(DesignError, match="set point"):
        setpoint_gain(plant, [0.0, 0.0])
    with pytest.raises(DesignError, match="zero at s = 0"):
        reference_state(plant)


@pytest.mark.parametrize(
    ("name", "x_ref"),
    [("example1", [1.0, 0.0]), ("example2", [0.0, 0.0, 4.0 / 3.0]), ("slfm", [1.0, 0.0, 0.0, 0.0])],
)
def test_reference_state_is_the_unit_output_equilibrium(name: str, x_ref: list[float]) -> None:
    """A x_ref + Bu u_ref = 0 and C x_ref = 1, solved by hand."""
    p = plants.preset(name)
    np.testing.assert_allclose(reference_state(p), x_ref, atol=1e-12)


@pytest.mark.parametrize(("name", "Kx"), [("example1", KX1), ("example2", KX2)])
@pytest.mark.parametrize("r", [0.0, 1.0])
def test_gesobc_zero_steady_state_error_under_constant_disturbance(
    name: str, Kx: np.ndarray, r: float
) -> None:
    """Linear plant, w = 3 from t = 0, 12 s: |y(T) - r| is at round-off level.

    Slowest loop mode is -2 (Example 1), the observer's at -5, so the transient has decayed by
    e^-24 ~ 4e-11 at T = 12 s. The offset an uncompensated loop would show is -C A-bar^-1 Bf w,
    2.5 for Example 1: the test could not pass by accident.
    """
    p = _linear(plants.preset(name))
    obs = ExtendedStateObserver(p, 0, poles=[-5.0] * (p.n + 1))
    loop = ClosedLoop(
        p, obs, GESOBC(p, Kx), setpoint=Constant(r), disturbance=Constant(3.0), x0=np.eye(p.n)[0]
    )
    res = simulate(loop, 12.0, dt=5e-3)
    assert res.diverged_at is None
    assert abs(res.y[-1] - r) < 1e-6
    # The observer really estimated the disturbance (d = w for the linear plant).
    assert res.d_hat[-1] == pytest.approx(3.0, abs=1e-6)


@pytest.mark.parametrize(("name", "Kx"), [("example1", KX1), ("example2", KX2)])
def test_egesobc_rejects_a_ramp_that_gesobc_does_not(name: str, Kx: np.ndarray) -> None:
    """w(t) = 0.5 t: the EGESO (k_d = 1) models d'' = 0, so its estimates are exact in steady
    state and u_g = -N_f/N_u d-hat removes d from y; the GESO lags a ramp and leaves an offset."""
    p = _linear(plants.preset(name))
    ramp = Piecewise((0.0, 100.0), (0.0, 50.0), "linear")
    x0 = np.eye(p.n)[0]
    geso = ExtendedStateObserver(p, 0, poles=[-5.0] * (p.n + 1))
    egeso = ExtendedStateObserver(p, 1, poles=[-5.0] * (p.n + 2))
    comp = synthesize_compensator(p, Kx)
    r_e = simulate(ClosedLoop(p, egeso, EGESOBC(p, Kx, comp), disturbance=ramp, x0=x0), 14.0, dt=5e-3)
    r_g = simulate(ClosedLoop(p, geso, GESOBC(p, Kx), disturbance=ramp, x0=x0), 14.0, dt=5e-3)
    assert abs(r_e.y[-1]) < 1e-6
    assert abs(r_g.y[-1]) > 1e-3
