"""Set-point r(t) and external disturbance w(t) profiles, built from YAML-friendly dicts.

Set points: ``constant``, ``step``, ``staircase`` (multilevel), ``sine``, ``piecewise``.
Disturbances: the same shapes plus ``pulse`` (a window), ``exp_transient``
(a (t - t0) e^(-(t - t0)/tau), Example 2's 5 (t - 5) e^(-(t - 5)/2)), ``impulse`` (a short pulse
of given area) and ``sum``. Every profile is a callable of time returning a float.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from .errors import ConfigurationError, as_finite_float

Profile = Callable[[float], float]


@dataclass(frozen=True)
class Constant:
    value: float = 0.0

    def __call__(self, t: float) -> float:
        return self.value


@dataclass(frozen=True)
class Step:
    """``initial`` before ``time``, ``final`` from ``time`` on."""

    time: float
    final: float
    initial: float = 0.0

    def __call__(self, t: float) -> float:
        return self.final if t >= self.time else self.initial


@dataclass(frozen=True)
class Pulse:
    """``amplitude`` for start <= t < stop, zero elsewhere (the SLFM's 11 <= t < 12 s)."""

    start: float
    stop: float
    amplitude: float

    def __call__(self, t: float) -> float:
        return self.amplitude if self.start <= t < self.stop else 0.0


@dataclass(frozen=True)
class ExpTransient:
    """amplitude (t - start) e^(-(t - start) / time_constant) for t >= start (Example 2)."""

    start: float
    amplitude: float
    time_constant: float

    def __call__(self, t: float) -> float:
        if t < self.start:
            return 0.0
        s = t - self.start
        return self.amplitude * s * float(np.exp(-s / self.time_constant))


@dataclass(frozen=True)
class Sine:
    """offset + amplitude sin(2 pi frequency (t - start) + phase) for t >= start, else offset."""

    amplitude: float
    frequency: float
    offset: float = 0.0
    phase: float = 0.0
    start: float = 0.0

    def __call__(self, t: float) -> float:
        if t < self.start:
            return self.offset
        return self.offset + self.amplitude * float(
            np.sin(2 * np.pi * self.frequency * (t - self.start) + self.phase)
        )


@dataclass(frozen=True)
class Piecewise:
    """Values at ``times``; held (zero-order) or linearly interpolated between them.

    Before the first time the first value applies; a staircase is a held piecewise profile.
    """

    times: tuple[float, ...]
    values: tuple[float, ...]
    interpolation: str = "hold"

    def __call__(self, t: float) -> float:
        if self.interpolation == "linear":
            return float(np.interp(t, self.times, self.values))
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.values[max(i, 0)]


@dataclass(frozen=True)
class Sum:
    terms: tuple[Profile, ...]

    def __call__(self, t: float) -> float:
        return float(sum(term(t) for term in self.terms))


def _field(spec: Mapping, key: str, where: str, default: object = None) -> float:
    if key not in spec:
        if default is None:
            raise ConfigurationError(f"{where}.{key}: missing")
        return float(default)  # type: ignore[arg-type]
    return as_finite_float(spec[key], f"{where}.{key}")


def _series(spec: Mapping, key: str, where: str) -> tuple[float, ...]:
    raw = spec.get(key)
    if not isinstance(raw, (list, tuple)) or not raw:
        raise ConfigurationError(f"{where}.{key}: expected a non-empty list")
    return tuple(as_finite_float(v, f"{where}.{key}[{i}]") for i, v in enumerate(raw))


_FIELDS = {
    "constant": {"value"},
    "step": {"time", "final", "initial"},
    "pulse": {"start", "stop", "amplitude"},
    "impulse": {"time", "area", "width"},
    "exp_transient": {"start", "amplitude", "time_constant"},
    "sine": {"amplitude", "frequency", "offset", "phase", "start"},
    "piecewise": {"times", "values", "interpolation"},
    "staircase": {"times", "levels"},
    "sum": {"terms"},
}


def profile_from_dict(spec: object, where: str = "profile") -> Profile:
    """Build a profile from ``{"type": ..., fields}``; ``None`` or a bare number is a constant.

    Raises
    ------
    ConfigurationError
        Naming ``where`` and the offending field for unknown types, unknown or missing fields.
    """
    if spec is None:
        return Constant(0.0)
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        return Constant(as_finite_float(spec, where))
    if not isinstance(spec, Mapping):
        raise ConfigurationError(f"{where}: expected a mapping with a 'type', got {spec!r}")
    kind = spec.get("type")
    if kind not in _FIELDS:
        known = ", ".join(sorted(_FIELDS))
        raise ConfigurationError(f"{where}.type: unknown {kind!r} (known: {known})")
    extra = set(spec) - _FIELDS[kind] - {"type"}
    if extra:
        raise ConfigurationError(f"{where}: unknown field(s) {sorted(extra)} for type {kind!r}")
    if kind == "constant":
        return Constant(_field(spec, "value", where, 0.0))
    if kind == "step":
        return Step(
            _field(spec, "time", where), _field(spec, "final", where), _field(spec, "initial", where, 0.0)
        )
    if kind == "pulse":
        start, stop = _field(spec, "start", where), _field(spec, "stop", where)
        if stop <= start:
            raise ConfigurationError(f"{where}.stop: must be after start ({start})")
        return Pulse(start, stop, _field(spec, "amplitude", where))
    if kind == "impulse":
        width = _field(spec, "width", where, 0.01)
        if width <= 0:
            raise ConfigurationError(f"{where}.width: must be positive")
        t0 = _field(spec, "time", where)
        return Pulse(t0, t0 + width, _field(spec, "area", where) / width)
    if kind == "exp_transient":
        tau = _field(spec, "time_constant", where)
        if tau <= 0:
            raise ConfigurationError(f"{where}.time_constant: must be positive")
        return ExpTransient(_field(spec, "start", where), _field(spec, "amplitude", where), tau)
    if kind == "sine":
        return Sine(
            _field(spec, "amplitude", where),
            _field(spec, "frequency", where),
            _field(spec, "offset", where, 0.0),
            _field(spec, "phase", where, 0.0),
            _field(spec, "start", where, 0.0),
        )
    if kind in ("piecewise", "staircase"):
        times = _series(spec, "times", where)
        values = _series(spec, "values" if kind == "piecewise" else "levels", where)
        if len(times) != len(values):
            raise ConfigurationError(f"{where}: times and values differ in length")
        if any(b <= a for a, b in pairwise(times)):
            raise ConfigurationError(f"{where}.times: must be strictly increasing")
        interp = spec.get("interpolation", "hold") if kind == "piecewise" else "hold"
        if interp not in ("hold", "linear"):
            raise ConfigurationError(f"{where}.interpolation: unknown {interp!r} (known: hold, linear)")
        return Piecewise(times, values, interp)
    terms = spec.get("terms")
    if not isinstance(terms, list) or not terms:
        raise ConfigurationError(f"{where}.terms: expected a non-empty list")
    return Sum(tuple(profile_from_dict(t, f"{where}.terms[{i}]") for i, t in enumerate(terms)))
