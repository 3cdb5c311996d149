"""The real sensor between the plant and the observer: encoder quantization, measurement noise
and a transport delay of whole samples.

The core's sampled simulation and the plant simulator node apply the same :class:`Sensor` to
the same samples (quantization and delay are deterministic), so a lockstep run over ROS with a
sensor model equals the core's to the last bit. The noise on alpha (one seeded generator, one
draw a sample) reaches ``joint_states`` only: the observer does not measure alpha.

For the SLFM the observer measures y = theta (a quadrature encoder: 4096 counts per revolution
on the SRV02); the tip deflection alpha goes to ``joint_states`` only, through a strain gauge
whose noise is modelled here as white and Gaussian.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigurationError


@dataclass
class Sensor:
    """What the sensors add to the true state.

    Parameters
    ----------
    counts_per_rev
        Encoder resolution of y in counts per revolution (y in rad); 0 = exact.
    alpha_noise_std
        Standard deviation of the noise on the tip deflection [rad] (joint_states); 0 = none.
    delay_samples
        The measurement of sample k carries y of sample k - ``delay_samples`` (y_0 before).
    seed
        Seed of the noise generator.
    """

    counts_per_rev: int = 0
    alpha_noise_std: float = 0.0
    delay_samples: int = 0
    seed: int = 0
    _past: deque[float] = field(init=False, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if int(self.counts_per_rev) != self.counts_per_rev or self.counts_per_rev < 0:
            raise ConfigurationError(f"sensor counts_per_rev: a count >= 0, got {self.counts_per_rev}")
        if not (math.isfinite(self.alpha_noise_std) and self.alpha_noise_std >= 0):
            raise ConfigurationError(f"sensor alpha_noise_std: >= 0, got {self.alpha_noise_std}")
        if int(self.delay_samples) != self.delay_samples or self.delay_samples < 0:
            raise ConfigurationError(f"sensor delay_samples: a count >= 0, got {self.delay_samples}")
        self._past = deque(maxlen=int(self.delay_samples) + 1)
        self._rng = np.random.default_rng(self.seed)

    @property
    def exact(self) -> bool:
        return not (self.counts_per_rev or self.alpha_noise_std or self.delay_samples)

    def quantize(self, y: float) -> float:
        """y [rad] as the encoder reads it: the nearest whole count."""
        if not self.counts_per_rev:
            return y
        step = 2.0 * math.pi / self.counts_per_rev
        return round(y / step) * step

    def measure(self, y: float) -> float:
        """The measured output of this sample (call once a sample, in order): quantized, then
        delayed by ``delay_samples``."""
        self._past.append(self.quantize(y))
        return self._past[0]  # y of d samples ago (the first sample's until there are d)

    def alpha(self, alpha: float) -> float:
        """The tip deflection as the strain gauge reads it (call once a sample, in order)."""
        if not self.alpha_noise_std:
            return alpha
        return alpha + float(self._rng.normal(0.0, self.alpha_noise_std))
