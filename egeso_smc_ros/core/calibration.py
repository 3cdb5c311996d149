"""Sensor calibration: driver units (encoder counts, strain-gauge volts, rad) to SI units."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Calibration:
    """value = sign * scale * (raw - offset), offset in driver units; rates have no offset.

    For an encoder of N counts per revolution, scale = 2 pi / N (rad per count); for the
    SRV02 flexgauge, scale = K_GAGE (rad per volt).
    """

    scale: float
    offset: float
    sign: float

    def position(self, raw: float) -> float:
        return self.sign * self.scale * (raw - self.offset)

    def rate(self, raw: float) -> float:
        return self.sign * self.scale * raw
