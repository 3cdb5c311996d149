"""The sensor model against closed forms: counts of an encoder, a delay line, seeded noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from egeso_smc_ros.core import load_scenario, simulate
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.sensor import Sensor

STEP = 2.0 * math.pi / 4096


@given(st.floats(min_value=-10.0, max_value=10.0))
def test_quantized_angle_is_the_nearest_whole_count(y: float) -> None:
    q = Sensor(counts_per_rev=4096).quantize(y)
    counts = q / STEP
    assert abs(counts - round(counts)) < 1e-9  # a whole count
    assert abs(q - y) <= STEP / 2 + 1e-12  # the nearest one


def test_exact_sensor_changes_nothing() -> None:
    sensor = Sensor()
    assert sensor.exact
    assert [sensor.measure(v) for v in (0.1, 0.2, 0.3)] == [0.1, 0.2, 0.3]
    assert sensor.alpha(0.25) == 0.25


def test_delay_gives_the_value_of_d_samples_ago_and_the_first_before() -> None:
    sensor = Sensor(delay_samples=2)
    assert [sensor.measure(float(k)) for k in range(6)] == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0]


def test_noise_is_seeded_and_has_the_asked_spread() -> None:
    a, b = Sensor(alpha_noise_std=0.01, seed=7), Sensor(alpha_noise_std=0.01, seed=7)
    draws = np.array([a.alpha(0.0) for _ in range(20_000)])
    assert draws.tolist()[:5] == [b.alpha(0.0) for _ in range(5)]
    assert abs(draws.mean()) < 3 * 0.01 / math.sqrt(len(draws))
    assert draws.std() == pytest.approx(0.01, rel=0.03)


@pytest.mark.parametrize(
    ("field", "value"),
    [("counts_per_rev", -1), ("counts_per_rev", 2.5), ("delay_samples", -1), ("alpha_noise_std", -0.1)],
)
def test_bad_settings_are_named(field: str, value: float) -> None:
    with pytest.raises(ConfigurationError, match=field):
        Sensor(**{field: value})


def test_the_sampled_loop_with_an_encoder_still_tracks_and_continuous_mode_refuses_a_sensor() -> None:
    sc = load_scenario("slfm")
    exact = simulate(sc.build_loop("proposed"), 3.0, sc.step, mode="sampled")
    coarse = simulate(sc.build_loop("proposed"), 3.0, sc.step, mode="sampled", sensor=Sensor(4096))
    assert np.array_equal(exact.t, coarse.t) and not np.array_equal(exact.u, coarse.u)
    assert abs(coarse.y[-1] - exact.y[-1]) < 4 * STEP  # within a few counts of the same end
    with pytest.raises(ConfigurationError, match="sensor"):
        simulate(sc.build_loop("proposed"), 1.0, sc.step, mode="continuous", sensor=Sensor(4096))
