"""Calibration against closed forms: an encoder's counts and a strain gauge's volts in rad."""

from __future__ import annotations

import math

import pytest

from egeso_smc_ros.core.calibration import Calibration


def test_encoder_counts_to_rad() -> None:
    """4096 counts per revolution: a quarter turn from the offset is pi/2, either sign."""
    cal = Calibration(2.0 * math.pi / 4096, offset=100.0, sign=1.0)
    assert cal.position(100.0 + 1024) == pytest.approx(math.pi / 2, rel=1e-15)
    assert cal.position(100.0) == 0.0
    flipped = Calibration(2.0 * math.pi / 4096, offset=100.0, sign=-1.0)
    assert flipped.position(100.0 + 1024) == pytest.approx(-math.pi / 2, rel=1e-15)


def test_rates_ignore_the_offset() -> None:
    cal = Calibration(scale=0.5, offset=7.0, sign=-1.0)
    assert cal.rate(4.0) == -2.0
    assert cal.position(7.0) == 0.0 and cal.position(9.0) == -1.0
