"""Set-point r(t) and external disturbance w(t) profiles, built from YAML-friendly dicts.

Set points: ``constant``, ``step``, ``staircase`` (multilevel), ``sine``, ``piecewise``, and the
excitation signals of an identification experiment, ``chirp`` (a swept sine, linear or
logarithmic sweep) and ``prbs`` (a maximum-length pseudo-random binary sequence).
Disturbances: the same shapes plus ``pulse`` (a window), ``exp_transient``
(a (t - t0) e^(-(t - t0)/tau), Example 2's 5 (t - 5) e^(-(t - 5)/2)), ``impulse`` (a short pulse
of given area) and ``sum``. Every profile is a callable of time returning a float.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from scipy.signal import max_len_seq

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
class Chirp:
    """A swept sine: offset + amplitude sin(phi(t - start)) for start <= t < start + duration,
    offset elsewhere.

    The instantaneous frequency phi'(s) / (2 pi) goes from f0 = ``start_frequency`` to
    f1 = ``end_frequency`` [Hz] over T = ``duration``:

    - ``linear``: f(s) = f0 + (f1 - f0) s / T, phi(s) = 2 pi (f0 s + (f1 - f0) s^2 / (2 T));
    - ``logarithmic``: f(s) = f0 k^(s/T) with k = f1 / f0 (the same time in every decade, the
      usual choice for a Bode-plot band), phi(s) = 2 pi f0 T (k^(s/T) - 1) / ln k.

    phi(0) = 0: the sweep leaves the offset without a jump (it may end with one).
    """

    amplitude: float
    start_frequency: float
    end_frequency: float
    duration: float
    sweep: str = "logarithmic"
    offset: float = 0.0
    start: float = 0.0

    def phase(self, s: float) -> float:
        """phi(s) [rad], s = t - start in [0, duration]."""
        f0, f1, T = self.start_frequency, self.end_frequency, self.duration
        if self.sweep == "linear":
            return 2.0 * math.pi * (f0 * s + (f1 - f0) * s * s / (2.0 * T))
        log_k = math.log(f1 / f0)
        return 2.0 * math.pi * f0 * T * math.expm1(log_k * s / T) / log_k

    def __call__(self, t: float) -> float:
        s = t - self.start
        if not 0.0 <= s < self.duration:
            return self.offset
        return self.offset + self.amplitude * math.sin(self.phase(s))


@dataclass(frozen=True)
class Prbs:
    """A pseudo-random binary sequence: offset + amplitude (2 b_i - 1) for bit i of ``bits``,
    each held ``bit_time`` from ``start`` on; offset before and after the last bit.

    The bits are a maximum-length shift-register sequence (an m-sequence,
    ``scipy.signal.max_len_seq``): its spectrum is flat to within 3 dB up to about
    0.44 / bit_time and repeats with period (2^n - 1) bit_time (see :func:`prbs_bits`).
    """

    amplitude: float
    bit_time: float
    bits: tuple[int, ...]
    offset: float = 0.0
    start: float = 0.0

    def __call__(self, t: float) -> float:
        # The tolerance puts a sample time that is a whole number of bits into the new bit,
        # as floor() of a quotient such as 0.15 / 0.05 = 2.9999999999999996 would not.
        i = math.floor((t - self.start) / self.bit_time + 1e-9)
        if not 0 <= i < len(self.bits):
            return self.offset
        return self.offset + self.amplitude * (2 * self.bits[i] - 1)


def prbs_bits(length: int, seed: int) -> tuple[int, ...]:
    """``length`` bits of the m-sequence of n = max(2, ceil(log2(length + 1))) bits, whose shift
    register starts in a state drawn from ``seed`` (never all zeros): one full period when
    length = 2^n - 1."""
    nbits = max(2, math.ceil(math.log2(length + 1)))
    state = np.random.default_rng(seed).integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    seq, _ = max_len_seq(nbits, state=state, length=length)
    return tuple(int(b) for b in seq)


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


def _positive(spec: Mapping, key: str, where: str, default: object = None) -> float:
    value = _field(spec, key, where, default)
    if value <= 0:
        raise ConfigurationError(f"{where}.{key}: must be positive, got {value}")
    return value


def _integer(spec: Mapping, key: str, where: str, minimum: int, default: int | None = None) -> int:
    value = spec.get(key, default)
    if value is None:
        raise ConfigurationError(f"{where}.{key}: missing")
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigurationError(f"{where}.{key}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _series(spec: Mapping, key: str, where: str) -> tuple[float, ...]:
    raw = spec.get(key)
    if not isinstance(raw, (list, tuple)) or not raw:
        raise ConfigurationError(f"{where}.{key}: expected a non-empty list")
    return tuple(as_finite_float(v, f"{where}.{key}[{i}]") for i, v in enumerate(raw))


def _step(spec: Mapping, where: str) -> Profile:
    initial = _field(spec, "initial", where, 0.0)
    return Step(_field(spec, "time", where), _field(spec, "final", where), initial)


def _pulse(spec: Mapping, where: str) -> Profile:
    start, stop = _field(spec, "start", where), _field(spec, "stop", where)
    if stop <= start:
        raise ConfigurationError(f"{where}.stop: must be after start ({start})")
    return Pulse(start, stop, _field(spec, "amplitude", where))


def _impulse(spec: Mapping, where: str) -> Profile:
    width = _positive(spec, "width", where, 0.01)
    t0 = _field(spec, "time", where)
    return Pulse(t0, t0 + width, _field(spec, "area", where) / width)


def _exp_transient(spec: Mapping, where: str) -> Profile:
    tau = _positive(spec, "time_constant", where)
    return ExpTransient(_field(spec, "start", where), _field(spec, "amplitude", where), tau)


def _sine(spec: Mapping, where: str) -> Profile:
    return Sine(
        _field(spec, "amplitude", where),
        _field(spec, "frequency", where),
        _field(spec, "offset", where, 0.0),
        _field(spec, "phase", where, 0.0),
        _field(spec, "start", where, 0.0),
    )


def _chirp(spec: Mapping, where: str) -> Profile:
    sweep = spec.get("sweep", "logarithmic")
    if sweep not in CHIRP_SWEEPS:
        raise ConfigurationError(f"{where}.sweep: unknown {sweep!r} (known: {', '.join(CHIRP_SWEEPS)})")
    f0 = _field(spec, "start_frequency", where)
    f1 = _field(spec, "end_frequency", where)
    if sweep == "logarithmic":
        # f0 k^(s/T) needs both ends positive and distinct (ln k divides the phase).
        if f0 <= 0 or f1 <= 0 or f0 == f1:
            raise ConfigurationError(
                f"{where}: a logarithmic sweep needs positive, distinct start_frequency and end_frequency "
                f"(got {f0}, {f1}); use sweep: linear or a sine for one frequency"
            )
    elif f0 < 0 or f1 < 0:
        raise ConfigurationError(f"{where}: frequencies must be >= 0 (got {f0}, {f1})")
    return Chirp(
        _field(spec, "amplitude", where),
        f0,
        f1,
        _positive(spec, "duration", where),
        str(sweep),
        _field(spec, "offset", where, 0.0),
        _field(spec, "start", where, 0.0),
    )


def _prbs(spec: Mapping, where: str) -> Profile:
    length = _integer(spec, "length", where, minimum=2)
    if length > PRBS_MAX_LENGTH:
        raise ConfigurationError(f"{where}.length: at most {PRBS_MAX_LENGTH} bits, got {length}")
    return Prbs(
        _field(spec, "amplitude", where),
        _positive(spec, "bit_time", where),
        prbs_bits(length, _integer(spec, "seed", where, minimum=0, default=0)),
        _field(spec, "offset", where, 0.0),
        _field(spec, "start", where, 0.0),
    )


def _piecewise(spec: Mapping, where: str) -> Profile:
    kind = spec["type"]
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


def _sum(spec: Mapping, where: str) -> Profile:
    terms = spec.get("terms")
    if not isinstance(terms, list) or not terms:
        raise ConfigurationError(f"{where}.terms: expected a non-empty list")
    return Sum(tuple(profile_from_dict(t, f"{where}.terms[{i}]") for i, t in enumerate(terms)))


#: The sweeps of a chirp.
CHIRP_SWEEPS = ("linear", "logarithmic")
#: Longest PRBS accepted (the bits are held in memory): about 28 h at 10 ms a bit.
PRBS_MAX_LENGTH = 10_000_000

#: Each profile type: its fields and its builder.
_BUILDERS: dict[str, tuple[set[str], Callable[[Mapping, str], Profile]]] = {
    "constant": ({"value"}, lambda spec, where: Constant(_field(spec, "value", where, 0.0))),
    "step": ({"time", "final", "initial"}, _step),
    "pulse": ({"start", "stop", "amplitude"}, _pulse),
    "impulse": ({"time", "area", "width"}, _impulse),
    "exp_transient": ({"start", "amplitude", "time_constant"}, _exp_transient),
    "sine": ({"amplitude", "frequency", "offset", "phase", "start"}, _sine),
    "chirp": (
        {"amplitude", "start_frequency", "end_frequency", "duration", "sweep", "offset", "start"},
        _chirp,
    ),
    "prbs": ({"amplitude", "bit_time", "length", "seed", "offset", "start"}, _prbs),
    "piecewise": ({"times", "values", "interpolation"}, _piecewise),
    "staircase": ({"times", "levels"}, _piecewise),
    "sum": ({"terms"}, _sum),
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
    if kind not in _BUILDERS:
        known = ", ".join(sorted(_BUILDERS))
        raise ConfigurationError(f"{where}.type: unknown {kind!r} (known: {known})")
    fields, build = _BUILDERS[kind]
    extra = set(spec) - fields - {"type"}
    if extra:
        raise ConfigurationError(f"{where}: unknown field(s) {sorted(extra)} for type {kind!r}")
    return build(spec, where)
