"""Uncertainty of a robustness sweep: what changes from one closed loop of a batch to the next.

Robustness here means: every controller is designed **once, on the nominal model** of the
scenario (its ``plant``), and that same design runs unchanged on every perturbed plant of the
sweep. Nothing is re-designed per member; :meth:`Uncertainty.describe` says so in one line for
the output of a sweep.

The ``uncertainty:`` mapping of a scenario
------------------------------------------
::

    uncertainty:
      samples: 1000            # random draws (per grid point); required with random distributions
      seed: 0                  # integer >= 0 (default 0)
      constants:               # SLFM physical constants, eq. 40-41 (plant preset slfm or slfm_quanser)
        Ks: {uniform_pct: 20}
        Rm: {normal: {sd_pct: 5}}
        eta_g: {values: [0.85, 0.9]}
        Kt: {grid: {pct: [-20, 0, 20]}}
      matrices:                # entries of any plant, 0-based numpy indices: A[i,j], Bu[i], Bf[i], C[j]
        "A[2,1]": {uniform_pct: 10}
      sample_time: {values: [0.001, 0.002]}   # s; discrete only (the batch engine runs one per batch)
      delay_samples: {values: [0, 1, 2]}      # transport delay of y in whole samples
      encoder_counts: {values: [1024, 4096]}  # counts per revolution of y; 0 = exact
      disturbance_scale: {uniform: [0.5, 1.5]}  # factor on the scenario's disturbance profile

Every entry is optional; a parameter left out keeps its nominal value (the plant's constants and
matrices, the scenario's ``step`` as sample time, no delay, an exact encoder, scale 1).

Distributions (exactly one per parameter; ``pct`` is relative to the nominal value):

``uniform_pct: p``
    nominal * (1 + U(-p, p) / 100).
``uniform: [lo, hi]``
    U(lo, hi), absolute.
``normal: {sd_pct: s}`` or ``normal: {sd: s}``
    N(nominal, sd), sd = s % of |nominal| or absolute. Unbounded: a non-physical draw is an
    error naming the member.
``values: [v1, v2, ...]``
    one of the listed values per member, each equally likely (random).
``grid: [v1, v2, ...]`` or ``grid: {pct: [p1, p2, ...]}``
    every value is run: the members are the Cartesian product of all grids (in the order the
    parameters are written, the last fastest), each grid point repeated ``samples`` times with
    fresh draws of the random parameters (``samples`` defaults to 1 when nothing is random).
a bare number
    that value for every member (a fixed off-nominal plant).

``sample_time``, ``delay_samples`` and ``encoder_counts`` are discrete: a number, ``values`` or
``grid`` (the counts as integers >= 0, the sample time positive and not above the horizon).

Members and seeds
-----------------
Member ``i`` (0 <= i < ``n_members``) is grid point ``i // samples``; its random parameters are
drawn from ``Generator(PCG64(SeedSequence(seed, spawn_key=(i, crc32(field)))))``, one generator
per member and parameter. Member ``i`` is therefore the same whether it is drawn alone, in any
chunk, on any machine, and adding a parameter leaves the draws of the others unchanged.

SLFM constants
--------------
The names are those of :class:`~.plant.QuanserFlexLinkConstants` (``Rm Kt Km Kg eta_g eta_m Beq
Jeq Ks Jl``); the paper's and common spellings are accepted as aliases (``K_stiff`` / ``K_s`` for
``Ks``, ``J_link`` for ``Jl``, ``J_eq``, ``B_eq``, ``R_m``, ``K_t``, ``K_m``, ``K_g``). With the
``slfm_quanser`` preset the perturbed plant is :func:`~.plant.slfm_from_constants` of the drawn
constants. With the ``slfm`` preset (eq. 42 as printed) each entry of eq. 42 is scaled by the
ratio of :func:`~.plant.slfm_from_constants` at the drawn and at the nominal constants, so that
zero perturbation gives eq. 42 exactly and a perturbation acts as it does physically. Matrix
entries are applied after the constants (a ``pct`` scales the entry as the constants left it, an
absolute value replaces it).

Bad input
---------
Each raises :class:`~.errors.ConfigurationError` with one line naming the field: an unknown name
(with the allowed names), a malformed distribution, a distribution whose range leaves the
physical range (``uniform_pct: 120`` on a stiffness, ``uniform_pct: 20`` on an efficiency of
0.9), a relative distribution on a nominal value of 0, constants on a plant that is not built
from them (the nominal model, hence the design, would not exist); a non-physical draw of an
unbounded distribution names the field and the member. A draw that makes a plant unstable is
not an error: it is a result (the member diverges).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from .errors import ConfigurationError, as_finite_float
from .plant import LinearPlant, QuanserFlexLinkConstants, slfm_from_constants
from .sensor import Sensor

#: Fields of the ``uncertainty:`` mapping.
UNCERTAINTY_KEYS = (
    "samples",
    "seed",
    "constants",
    "matrices",
    "sample_time",
    "delay_samples",
    "encoder_counts",
    "disturbance_scale",
)
#: Distribution kinds (see the module docstring).
DISTRIBUTIONS = ("uniform_pct", "uniform", "normal", "values", "grid")
#: SLFM constant names (:class:`~.plant.QuanserFlexLinkConstants`).
CONSTANT_NAMES = tuple(f.name for f in dataclasses.fields(QuanserFlexLinkConstants))
#: Accepted spellings of the constants, to the dataclass names.
CONSTANT_ALIASES = {
    "K_s": "Ks",
    "K_stiff": "Ks",
    "J_link": "Jl",
    "J_l": "Jl",
    "J_eq": "Jeq",
    "B_eq": "Beq",
    "R_m": "Rm",
    "K_t": "Kt",
    "K_m": "Km",
    "K_g": "Kg",
}
#: Plants whose nominal model is built from the SLFM constants.
SLFM_PLANTS = ("slfm", "slfm_quanser")
_EFFICIENCIES = ("eta_g", "eta_m")
_NONNEGATIVE = ("Beq",)
_MATRIX_KEY = re.compile(r"^\s*(A|Bu|Bf|C)\s*\[\s*(\d+)\s*(?:,\s*(\d+)\s*)?\]\s*$")


def _physical_problem(name: str, value: float) -> str | None:
    """Why ``value`` is not physical for the parameter ``name`` (None when it is)."""
    if name.startswith("constants."):
        const = name[len("constants.") :]
        if const in _EFFICIENCIES:
            return None if 0.0 < value <= 1.0 else "an efficiency must be in (0, 1]"
        if const in _NONNEGATIVE:
            return None if value >= 0.0 else "must be >= 0"
        return None if value > 0.0 else "must be positive"
    if name == "sample_time":
        return None if value > 0.0 else "must be positive"
    if name in ("delay_samples", "encoder_counts"):
        return None if value >= 0 and float(value).is_integer() else "must be a whole number >= 0"
    if name == "disturbance_scale":
        return None if value >= 0.0 else "must be >= 0"
    return None  # matrix entries: any finite number


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigurationError(f"{where}: expected a number, got {value!r}")
    return as_finite_float(value, where)


def _numbers(value: object, where: str) -> tuple[float, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str) or not value:
        raise ConfigurationError(f"{where}: expected a non-empty list of numbers, got {value!r}")
    return tuple(_number(v, f"{where}[{k}]") for k, v in enumerate(value))


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution, resolved to absolute values.

    Parameters
    ----------
    field
        The parameter, as named in the spec and the draw records (``constants.Ks``, ``A[2,1]``,
        ``sample_time``, ...).
    kind
        ``fixed``, ``uniform_pct``, ``uniform``, ``normal``, ``values`` or ``grid``.
    nominal
        The nominal value the design uses.
    params
        ``uniform_pct``: (p,); ``uniform``: (lo, hi); ``normal``: (sd,); ``values``, ``grid``,
        ``fixed``: the absolute values.
    integer
        The parameter is a count (values returned as int).
    relative
        Given relative to the nominal value (``uniform_pct``, ``normal: {sd_pct}``,
        ``grid: {pct}``).
    """

    field: str
    kind: str
    nominal: float
    params: tuple[float, ...]
    integer: bool = False
    relative: bool = False

    @property
    def random(self) -> bool:
        """Drawn at random per member (not a grid or a fixed value)."""
        return self.kind in ("uniform_pct", "uniform", "normal", "values")

    def support(self) -> tuple[float, ...] | None:
        """The extreme (or all) values a draw can take; None when unbounded (normal)."""
        if self.kind == "uniform_pct":
            p = self.params[0] / 100.0
            return (self.nominal * (1.0 - p), self.nominal * (1.0 + p))
        if self.kind == "normal":
            return None if self.params[0] > 0 else (self.nominal,)
        return self.params

    def sample(self, rng: np.random.Generator) -> float:
        """One random draw (``random`` kinds only)."""
        if self.kind == "uniform_pct":
            return self.nominal * (1.0 + self.params[0] / 100.0 * rng.uniform(-1.0, 1.0))
        if self.kind == "uniform":
            return float(rng.uniform(self.params[0], self.params[1]))
        if self.kind == "normal":
            return float(rng.normal(self.nominal, self.params[0]))
        if self.kind == "values":
            return self.params[int(rng.integers(len(self.params)))]
        raise ValueError(f"{self.field}: {self.kind} is not drawn at random")

    def rebase(self, value: float, nominal: float) -> float:
        """``value`` drawn around :attr:`nominal`, carried over to another nominal value.

        Relative kinds scale (value * nominal / self.nominal), a normal with an absolute sd
        shifts, absolute values stay as drawn. Used for a matrix entry that the constants moved.
        """
        if self.relative:
            return value * (nominal / self.nominal)  # exact when the nominal did not move
        if self.kind == "normal":
            return value - self.nominal + nominal
        return value

    def describe(self) -> str:
        """Short human description (``Ks uniform ±20 %``)."""
        name = self.field.removeprefix("constants.")
        if self.kind == "uniform_pct":
            return f"{name} uniform ±{self.params[0]:g} %"
        if self.kind == "uniform":
            return f"{name} uniform [{self.params[0]:g}, {self.params[1]:g}]"
        if self.kind == "normal":
            return f"{name} normal sd {self.params[0]:g}"
        listed = ", ".join(f"{v:g}" for v in self.params)
        return f"{name} {'one of' if self.kind == 'values' else self.kind} [{listed}]"


def _distribution_params(kind: str, arg: object, nominal: float, here: str) -> tuple[float, ...]:
    """The parameters of a distribution of ``kind`` from its spec ``arg``, checked (``here`` names
    the field in errors)."""
    if kind == "uniform_pct":
        p = _number(arg, here)
        if p < 0:
            raise ConfigurationError(f"{here}: must be >= 0, got {p:g}")
        params: tuple[float, ...] = (p,)
    elif kind == "uniform":
        params = _numbers(arg, here)
        if len(params) != 2 or not params[0] < params[1]:
            raise ConfigurationError(f"{here}: expected [lo, hi] with lo < hi, got {arg!r}")
    elif kind == "normal":
        if not isinstance(arg, Mapping) or len(arg) != 1 or next(iter(arg)) not in ("sd", "sd_pct"):
            raise ConfigurationError(f"{here}: expected {{sd: s}} or {{sd_pct: s}}, got {arg!r}")
        ((unit, s),) = arg.items()
        sd = _number(s, f"{here}.{unit}")
        if sd < 0:
            raise ConfigurationError(f"{here}.{unit}: must be >= 0, got {sd:g}")
        params = (abs(nominal) * sd / 100.0 if unit == "sd_pct" else sd,)
    elif kind == "values":
        params = _numbers(arg, here)
    else:  # grid
        if isinstance(arg, Mapping):
            if set(arg) != {"pct"}:
                raise ConfigurationError(f"{here}: expected a list of values or {{pct: [...]}}, got {arg!r}")
            params = tuple(nominal * (1.0 + p / 100.0) for p in _numbers(arg["pct"], f"{here}.pct"))
        else:
            params = _numbers(arg, here)
    return params


def _check_physical(dist: Distribution, where: str) -> None:
    """Every value the distribution can take is physical (and whole for a count)."""
    for value in dist.support() or ():
        problem = _physical_problem(dist.field, value)
        if problem is None and dist.integer and not float(value).is_integer():
            problem = "must be a whole number"
        if problem is not None:
            raise ConfigurationError(f"{where}: reaches {value:g}, not physical ({problem})")


def parse_distribution(
    spec: object,
    nominal: float,
    field_name: str,
    where: str,
    *,
    integer: bool = False,
    discrete: bool = False,
) -> Distribution:
    """A :class:`Distribution` from its spec (see the module docstring), checked.

    Parameters
    ----------
    spec
        A number (fixed) or a one-key mapping ``{kind: parameters}``.
    nominal
        The parameter's nominal value (``pct`` is relative to it).
    field_name
        The parameter's name in the draw records.
    where
        The field, for error messages (``uncertainty.constants.Ks``).
    integer, discrete
        The parameter is a count / takes only listed values (no ``uniform``, ``normal``).

    Raises
    ------
    ConfigurationError
        One line naming ``where``: malformed spec, a range outside the physical range, a
        relative spec on a nominal 0, a continuous distribution for a discrete parameter.
    """
    if isinstance(spec, numbers.Real) and not isinstance(spec, bool):
        dist = Distribution(field_name, "fixed", nominal, (_number(spec, where),), integer)
    else:
        if not isinstance(spec, Mapping) or len(spec) != 1:
            raise ConfigurationError(
                f"{where}: expected a number or one of {{{', '.join(DISTRIBUTIONS)}: ...}}, got {spec!r}"
            )
        ((kind, arg),) = spec.items()
        if kind not in DISTRIBUTIONS:
            raise ConfigurationError(
                f"{where}: unknown distribution {kind!r} (allowed: {', '.join(DISTRIBUTIONS)})"
            )
        here = f"{where}.{kind}"
        if discrete and kind not in ("values", "grid"):
            raise ConfigurationError(
                f"{here}: {field_name} takes listed values only (a number, values or grid)"
            )
        relative = kind == "uniform_pct" or (
            kind == "normal" and isinstance(arg, Mapping) and "sd_pct" in arg
        )
        relative = relative or (kind == "grid" and isinstance(arg, Mapping))
        if relative and nominal == 0.0:
            raise ConfigurationError(f"{here}: relative to a nominal value of 0, which it cannot change")
        params = _distribution_params(kind, arg, nominal, here)
        dist = Distribution(field_name, kind, nominal, params, integer, relative)
    _check_physical(dist, where)
    if integer:
        dist = dataclasses.replace(dist, params=tuple(int(v) for v in dist.params))
    return dist


@dataclass(frozen=True)
class Draw:
    """The parameters of one member of a sweep.

    Parameters
    ----------
    member
        The member index (0-based, over the whole sweep).
    grid_point
        The index of its grid point (0 without grids).
    constants
        The SLFM constants the plant is built from (empty for other plants).
    matrices
        Perturbed matrix entries, ``A[2,1]``-style keys, as the plant has them.
    sample_time, delay_samples, encoder_counts, disturbance_scale
        The sample period [s], the transport delay of y [samples], the encoder resolution of y
        [counts per revolution, 0 = exact] and the factor on the disturbance profile.
    varied
        The names of the parameters the spec varies (the columns of :meth:`row`).
    """

    member: int
    grid_point: int
    constants: dict[str, float]
    matrices: dict[str, float]
    sample_time: float
    delay_samples: int
    encoder_counts: int
    disturbance_scale: float
    varied: tuple[str, ...] = ()

    def value(self, name: str) -> float:
        """A parameter by its record name (``constants.Ks``, ``A[2,1]``, ``sample_time``)."""
        if name.startswith("constants."):
            return self.constants[name[len("constants.") :]]
        if name in self.matrices:
            return self.matrices[name]
        return getattr(self, name)

    def row(self) -> dict[str, float | int]:
        """A flat record for a table row: ``member``, ``grid_point``, then the varied parameters."""
        return {
            "member": self.member,
            "grid_point": self.grid_point,
            **{k: self.value(k) for k in self.varied},
        }

    def sensor(self, seed: int = 0) -> Sensor:
        """The sensor of this member (encoder quantization and transport delay of y)."""
        return Sensor(counts_per_rev=self.encoder_counts, delay_samples=self.delay_samples, seed=seed)


@dataclass(frozen=True)
class MemberArrays:
    """Stacked per-member inputs of a batch (leading axis: members).

    ``A`` (N, n, n), ``Bu`` and ``Bf`` (N, n), ``C`` (N, n); ``sample_time``,
    ``disturbance_scale`` (N,) float; ``delay_samples``, ``encoder_counts`` (N,) int;
    ``members`` (N,) the member indices.
    """

    members: np.ndarray
    A: np.ndarray
    Bu: np.ndarray
    Bf: np.ndarray
    C: np.ndarray
    sample_time: np.ndarray
    delay_samples: np.ndarray
    encoder_counts: np.ndarray
    disturbance_scale: np.ndarray


#: The plant at the nominal constants, built once per set of constants (the ratio's denominator).
_reference_plant = functools.lru_cache(maxsize=8)(slfm_from_constants)


def matrix_entry(key: str, plant: LinearPlant, where: str) -> tuple[str, int, int, str]:
    """(matrix, row, column, canonical key) of an entry key such as ``A[2,1]`` or ``Bu[2]``
    (0-based numpy indices), or ConfigurationError naming ``where``."""
    m = _MATRIX_KEY.match(key)
    if not m:
        raise ConfigurationError(
            f"{where}: unknown entry {key!r} (allowed: A[i,j], Bu[i], Bf[i], C[j], 0-based indices)"
        )
    name, i, j = m.group(1), int(m.group(2)), m.group(3)
    if name in ("Bu", "Bf"):
        row, col = i, (0 if j is None else int(j))
    elif name == "C":
        row, col = (0, i) if j is None else (i, int(j))
    else:
        if j is None:
            raise ConfigurationError(f"{where}: A needs two indices, A[i,j], got {key!r}")
        row, col = i, int(j)
    shape = getattr(plant, name).shape
    if not (row < shape[0] and col < shape[1]):
        raise ConfigurationError(f"{where}: {key!r} lies outside {name}, which is {shape[0]}x{shape[1]}")
    return name, row, col, f"{name}[{row},{col}]"


@dataclass(frozen=True)
class Uncertainty:
    """A parsed ``uncertainty:`` spec over a nominal plant (see the module docstring).

    Build with :func:`parse_uncertainty`; ``draw(i)`` gives member ``i``, ``plant(draw)`` its
    perturbed plant.
    """

    nominal_plant: LinearPlant
    nominal_sample_time: float
    samples: int
    seed: int
    distributions: tuple[Distribution, ...]
    nominal_constants: QuanserFlexLinkConstants | None
    spec: Mapping[str, Any] = field(default_factory=dict)

    @property
    def grids(self) -> tuple[Distribution, ...]:
        """The grid parameters, in spec order."""
        return tuple(d for d in self.distributions if d.kind == "grid")

    @property
    def grid_points(self) -> int:
        """Number of points of the Cartesian product of the grids (1 without grids)."""
        return math.prod(len(d.params) for d in self.grids)

    @property
    def n_members(self) -> int:
        """Members of the sweep: grid points x samples."""
        return self.grid_points * self.samples

    @property
    def varied(self) -> tuple[str, ...]:
        """Names of the parameters the spec sets (record columns)."""
        return tuple(d.field for d in self.distributions)

    def with_overrides(self, samples: int | None = None, seed: int | None = None) -> Uncertainty:
        """The same spec with another sample count or seed (e.g. from the command line)."""
        samples = self.samples if samples is None else _count(samples, "samples", minimum=1)
        seed = self.seed if seed is None else _count(seed, "seed", minimum=0)
        return dataclasses.replace(self, samples=samples, seed=seed)

    def draw(self, member: int) -> Draw:
        """The parameters of member ``member``: the same alone, in a chunk or on any machine.

        Raises
        ------
        ConfigurationError
            A draw outside the physical range, naming the field and the member.
        """
        if not 0 <= member < self.n_members:
            raise IndexError(f"member {member} outside 0..{self.n_members - 1}")
        grid_point = member // self.samples
        sizes = [len(d.params) for d in self.grids]
        grid_index = dict(
            zip((d.field for d in self.grids), np.unravel_index(grid_point, sizes), strict=True)
        )
        values: dict[str, float] = {}
        for d in self.distributions:
            if d.kind == "grid":
                value = d.params[int(grid_index[d.field])]
            elif d.kind == "fixed":
                value = d.params[0]
            else:
                key = (member, zlib.crc32(d.field.encode()))
                rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=key)))
                value = d.sample(rng)
                problem = _physical_problem(d.field, value)
                if problem is not None:
                    raise ConfigurationError(
                        f"uncertainty.{d.field}: member {member} drew {value:g}, not physical ({problem})"
                    )
            values[d.field] = int(value) if d.integer else float(value)
        constants: dict[str, float] = {}
        if self.nominal_constants is not None:
            constants = {
                name: values.get(f"constants.{name}", getattr(self.nominal_constants, name))
                for name in CONSTANT_NAMES
            }
        matrices: dict[str, float] = {}
        entries = [(d, _MATRIX_KEY.match(d.field)) for d in self.distributions]
        plant = self._plant_from_constants(constants) if any(m for _, m in entries) else self.nominal_plant
        for d, m in entries:
            if m:
                name, row, col = m.group(1), int(m.group(2)), int(m.group(3))
                # Drawn around the nominal entry; carried over to the entry the constants left
                # (the same value when no constant is perturbed).
                matrices[d.field] = d.rebase(values[d.field], float(getattr(plant, name)[row, col]))
        return Draw(
            member=member,
            grid_point=grid_point,
            constants=constants,
            matrices=matrices,
            sample_time=float(values.get("sample_time", self.nominal_sample_time)),
            delay_samples=int(values.get("delay_samples", 0)),
            encoder_counts=int(values.get("encoder_counts", 0)),
            disturbance_scale=float(values.get("disturbance_scale", 1.0)),
            varied=self.varied,
        )

    def draws(self, start: int = 0, stop: int | None = None) -> list[Draw]:
        """Members ``start`` .. ``stop`` - 1 (default: all)."""
        stop = self.n_members if stop is None else min(stop, self.n_members)
        return [self.draw(i) for i in range(start, stop)]

    def _plant_from_constants(self, constants: Mapping[str, float]) -> LinearPlant:
        """The plant at these SLFM constants (the nominal plant without constants)."""
        plant = self.nominal_plant
        if not constants or self.nominal_constants is None:
            return plant
        built = slfm_from_constants(QuanserFlexLinkConstants(**constants))
        if plant.name == "slfm_quanser":
            return dataclasses.replace(plant, A=built.A, Bu=built.Bu)
        # eq. 42 as printed, scaled entrywise by the physical ratio (structural zeros stay 0).
        reference = _reference_plant(self.nominal_constants)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio_a = np.where(reference.A != 0.0, built.A / reference.A, 1.0)
            ratio_b = np.where(reference.Bu != 0.0, built.Bu / reference.Bu, 1.0)
        return dataclasses.replace(plant, A=plant.A * ratio_a, Bu=plant.Bu * ratio_b)

    def plant_at(self, values: Mapping[str, float]) -> LinearPlant:
        """The plant with the parameters ``values`` (record names, ``constants.Ks`` or
        ``A[2,1]``, absolute values) and every other plant parameter at nominal: a one-parameter
        perturbation, e.g. for stability margins.

        Raises
        ------
        ConfigurationError
            A name that is not a constant of this plant or a matrix entry, naming it; a
            non-physical constant (:func:`~.plant.slfm_from_constants`).
        """
        constants: dict[str, float] = {}
        matrices: dict[str, float] = {}
        for name, value in values.items():
            const = name.removeprefix("constants.")
            if name.startswith("constants.") and const in CONSTANT_NAMES and self.nominal_constants:
                constants[const] = float(value)
            elif _MATRIX_KEY.match(name):
                canonical = matrix_entry(name, self.nominal_plant, "plant_at")[3]
                matrices[canonical] = float(value)
            else:
                raise ConfigurationError(
                    f"plant_at: {name!r} is not a plant parameter of {self.nominal_plant.name!r}"
                )
        if constants:
            assert self.nominal_constants is not None
            constants = {**vars(self.nominal_constants), **constants}  # flat floats: no asdict
        draw = Draw(-1, 0, constants, matrices, self.nominal_sample_time, 0, 0, 1.0)
        return self.plant(draw)

    def plant(self, draw: Draw) -> LinearPlant:
        """The perturbed plant of ``draw``: constants first, then the matrix entries."""
        plant = self._plant_from_constants(draw.constants)
        if not draw.matrices:
            return plant
        mats = {name: getattr(plant, name).copy() for name in ("A", "Bu", "Bf", "C")}
        for key, value in draw.matrices.items():
            m = _MATRIX_KEY.match(key)
            assert m is not None  # keys were normalised at parse time
            mats[m.group(1)][int(m.group(2)), int(m.group(3))] = value
        return dataclasses.replace(plant, **mats)

    def arrays(self, draws: Sequence[Draw]) -> MemberArrays:
        """The perturbed plants and per-member settings of ``draws``, stacked for a batch."""
        plants = [self.plant(d) for d in draws]
        return MemberArrays(
            members=np.array([d.member for d in draws], dtype=int),
            A=np.stack([p.A for p in plants]) if plants else np.empty((0, *self.nominal_plant.A.shape)),
            Bu=np.stack([p.Bu[:, 0] for p in plants]) if plants else np.empty((0, self.nominal_plant.n)),
            Bf=np.stack([p.Bf[:, 0] for p in plants]) if plants else np.empty((0, self.nominal_plant.n)),
            C=np.stack([p.C[0] for p in plants]) if plants else np.empty((0, self.nominal_plant.n)),
            sample_time=np.array([d.sample_time for d in draws], dtype=float),
            delay_samples=np.array([d.delay_samples for d in draws], dtype=int),
            encoder_counts=np.array([d.encoder_counts for d in draws], dtype=int),
            disturbance_scale=np.array([d.disturbance_scale for d in draws], dtype=float),
        )

    def sample_time_groups(self, draws: Sequence[Draw]) -> dict[float, list[Draw]]:
        """``draws`` grouped by sample time (a batch runs one sample time), in first-seen order."""
        groups: dict[float, list[Draw]] = {}
        for d in draws:
            groups.setdefault(d.sample_time, []).append(d)
        return groups

    def describe(self) -> str:
        """One line for the output of a sweep: what is varied and that the design is nominal."""
        varied = "; ".join(d.describe() for d in self.distributions) or "nothing varied"
        grid = f" ({self.grid_points} grid points x {self.samples})" if self.grids else ""
        return (
            f"Controllers designed once on the nominal plant ({self.nominal_plant.name}) and run "
            f"unchanged on {self.n_members} perturbed plants{grid}, seed {self.seed}: {varied}"
        )


#: The relative spread of :func:`default_spec`, in percent.
DEFAULT_SPREAD_PCT = 10.0
#: SLFM constants :func:`default_spec` leaves out: the gear ratio is a count of teeth, exact.
EXACT_CONSTANTS = ("Kg",)


def default_spec(plant: LinearPlant, spread_pct: float = DEFAULT_SPREAD_PCT) -> dict[str, Any]:
    """An ``uncertainty:`` mapping for a scenario that has none: ``spread_pct`` (±10 %) on the
    plant's uncertain parameters.

    - A plant built from the SLFM constants (presets ``slfm``, ``slfm_quanser``): every constant
      of eq. 40-41 but the gear ratio Kg (a count of teeth): Rm, Kt, Km, eta_g, eta_m, Beq, Jeq,
      Ks, Jl.
    - Any other plant: every non-zero entry of A and Bu except an off-diagonal 1 that is alone
      in its row of A (an integrator chain, x_i' = x_j, i != j: kinematics, not a parameter).
      Bf only shapes the disturbance input and C is the sensor's calibration; neither is varied.
    """
    spread = {"uniform_pct": float(spread_pct)}
    if plant.name in SLFM_PLANTS:
        names = [n for n in CONSTANT_NAMES if n not in EXACT_CONSTANTS]
        return {"samples": 1, "constants": {n: dict(spread) for n in names}}
    entries: dict[str, Any] = {}
    for i, row in enumerate(plant.A):
        nonzero = np.flatnonzero(row)
        for j in nonzero:
            if not (len(nonzero) == 1 and row[j] == 1.0 and j != i):
                entries[f"A[{i},{j}]"] = dict(spread)
    for i in np.flatnonzero(plant.Bu[:, 0]):
        entries[f"Bu[{i}]"] = dict(spread)
    return {"samples": 1, "matrices": entries} if entries else {"samples": 1}


def _count(value: object, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigurationError(f"{where}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _constant_distributions(
    constants: object, plant: LinearPlant, here: str
) -> tuple[QuanserFlexLinkConstants | None, list[Distribution]]:
    """``uncertainty.constants``: the nominal SRV02 constants and one distribution a constant."""
    if constants is None:
        return None, []
    if not isinstance(constants, Mapping) or not constants:
        raise ConfigurationError(f"{here}: expected a non-empty mapping of constant: distribution")
    if plant.name not in SLFM_PLANTS:
        where = here.rsplit(".", 1)[0]
        raise ConfigurationError(
            f"{here}: the nominal plant {plant.name!r} is not built from physical constants (only the "
            f"presets {', '.join(SLFM_PLANTS)} are), so there is no nominal design to perturb; "
            f"perturb its entries under {where}.matrices"
        )
    nominal_constants = QuanserFlexLinkConstants()
    dists: list[Distribution] = []
    seen: dict[str, str] = {}
    for key, dspec in constants.items():
        name = CONSTANT_ALIASES.get(str(key), str(key))
        if name not in CONSTANT_NAMES:
            raise ConfigurationError(
                f"{here}: unknown constant {key!r} (allowed: {', '.join(CONSTANT_NAMES)}; "
                f"aliases: {', '.join(CONSTANT_ALIASES)})"
            )
        if name in seen:
            raise ConfigurationError(f"{here}: {key!r} and {seen[name]!r} are the same constant {name}")
        seen[name] = str(key)
        nominal = getattr(nominal_constants, name)
        dists.append(parse_distribution(dspec, nominal, f"constants.{name}", f"{here}.{key}"))
    return nominal_constants, dists


def _matrix_distributions(matrices: object, plant: LinearPlant, here: str) -> list[Distribution]:
    """``uncertainty.matrices``: one distribution an entry of A, Bu, Bf or C."""
    if matrices is None:
        return []
    if not isinstance(matrices, Mapping) or not matrices:
        raise ConfigurationError(f"{here}: expected a non-empty mapping of 'A[i,j]': distribution")
    dists: list[Distribution] = []
    matrix_keys: dict[str, str] = {}
    for key, dspec in matrices.items():
        name, row, col, canonical = matrix_entry(str(key), plant, here)
        if canonical in matrix_keys:
            raise ConfigurationError(f"{here}: {key!r} and {matrix_keys[canonical]!r} are the same entry")
        matrix_keys[canonical] = str(key)
        nominal = float(getattr(plant, name)[row, col])
        dists.append(parse_distribution(dspec, nominal, canonical, f"{here}.{key}"))
    return dists


def _loop_distributions(
    spec: Mapping[str, Any], step: float, horizon: float | None, where: str
) -> list[Distribution]:
    """The loop's own uncertain parameters: sample time, delay, encoder counts, disturbance scale."""
    dists: list[Distribution] = []
    for name, nominal, integer in (
        ("sample_time", step, False),
        ("delay_samples", 0.0, True),
        ("encoder_counts", 0.0, True),
        ("disturbance_scale", 1.0, False),
    ):
        if name in spec:
            discrete = name != "disturbance_scale"
            dist = parse_distribution(
                spec[name], nominal, name, f"{where}.{name}", integer=integer, discrete=discrete
            )
            if name == "sample_time" and horizon is not None:
                longest = max(dist.params)
                if longest > horizon:
                    raise ConfigurationError(
                        f"{where}.sample_time: {longest:g} s exceeds the horizon {horizon:g} s"
                    )
            dists.append(dist)
    return dists


def parse_uncertainty(
    spec: object,
    plant: LinearPlant,
    step: float,
    horizon: float | None = None,
    where: str = "uncertainty",
) -> Uncertainty:
    """Check and parse an ``uncertainty:`` mapping over the nominal ``plant``.

    Parameters
    ----------
    spec
        The mapping (see the module docstring).
    plant
        The nominal plant (the scenario's), on which the controllers are designed.
    step
        The scenario's step: the nominal sample time.
    horizon
        The scenario's horizon; a sample time above it is refused.
    where
        Field name of the mapping in error messages.

    Raises
    ------
    ConfigurationError
        One line naming the field (see the module docstring).
    """
    if not isinstance(spec, Mapping):
        raise ConfigurationError(f"{where}: expected a mapping, got {type(spec).__name__}")
    extra = [k for k in spec if k not in UNCERTAINTY_KEYS]
    if extra:
        raise ConfigurationError(
            f"{where}: unknown field(s) {extra} (allowed: {', '.join(UNCERTAINTY_KEYS)})"
        )
    seed = _count(spec.get("seed", 0), f"{where}.seed", minimum=0)
    nominal_constants, dists = _constant_distributions(spec.get("constants"), plant, f"{where}.constants")
    dists += _matrix_distributions(spec.get("matrices"), plant, f"{where}.matrices")
    dists += _loop_distributions(spec, step, horizon, where)

    random = [d.field for d in dists if d.random]
    if "samples" in spec:
        samples = _count(spec["samples"], f"{where}.samples", minimum=1)
    elif random:
        raise ConfigurationError(
            f"{where}.samples: missing (how many random draws of {', '.join(random)} per grid point)"
        )
    else:
        samples = 1
    return Uncertainty(
        nominal_plant=plant,
        nominal_sample_time=step,
        samples=samples,
        seed=seed,
        distributions=tuple(dists),
        nominal_constants=nominal_constants,
        spec=dict(spec),
    )


def fixed_plant(
    spec: object, plant: LinearPlant, step: float, where: str = "plant_perturbation"
) -> LinearPlant:
    """One off-nominal plant from a spec in the ``uncertainty:`` form with fixed values only:
    ``constants`` and ``matrices`` given as numbers (absolute) or one-value grids
    (``{grid: {pct: [15]}}``), e.g. a simulated unit whose constants differ from the data sheet.

    Raises
    ------
    ConfigurationError
        One line: anything :func:`parse_uncertainty` refuses, a random distribution, more than one
        plant, or a field other than ``constants`` and ``matrices``.
    """
    if not isinstance(spec, Mapping):
        raise ConfigurationError(f"{where}: expected a mapping of constants and/or matrices, got {spec!r}")
    extra = [k for k in spec if k not in ("constants", "matrices")]
    if extra:
        raise ConfigurationError(f"{where}: only constants and matrices can be fixed here, not {extra}")
    # samples: 1 so that a random distribution gets the message below, not "samples: missing".
    uncertainty = parse_uncertainty({**spec, "samples": 1}, plant, step, where=where)
    random = [d.field for d in uncertainty.distributions if d.random]
    if random or uncertainty.n_members != 1:
        what = ", ".join(random) if random else f"{uncertainty.n_members} grid points"
        raise ConfigurationError(f"{where}: one fixed plant expected, got random or several values ({what})")
    return uncertainty.plant(uncertainty.draw(0))


def perturbed_plant(
    nominal: LinearPlant, text: str, step: float, where: str = "parameter plant_perturbation"
) -> LinearPlant:
    """``nominal``, or the fixed off-nominal plant (:func:`fixed_plant`) that ``text`` gives as
    YAML, e.g. ``{constants: {Km: 0.0088205, Ks: 1.4913}}``; an empty text keeps ``nominal``."""
    if not text.strip():
        return nominal
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigurationError(f"{where}: not valid YAML: {text!r}") from None
    return fixed_plant(spec, nominal, step, where)
