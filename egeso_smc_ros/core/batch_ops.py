"""The batch engine's vectorised operations: row-wise BLAS products, the members' switching
function and internal disturbance term, and the checks that the members share one structure.

Each product is a stacked ``matmul`` (one BLAS call per member), the call the single run makes
for that member, so that the batch computes the single run's floating-point operations.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from .affine_rk4 import SCALAR_INTERNAL_TERMS
from .controllers import LESOSMC, Controller
from .errors import ConfigurationError
from .plant import INTERNAL_TERMS


def bdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products a_i . b_i, (N, m) x (N, m) -> (N,): one BLAS ddot per row, the
    call ``float(a_i @ b_i)`` makes for two vectors."""
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


def bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Row-wise matrix-vector products A_i x_i, (N, p, m) x (N, m) -> (N, p): one BLAS gemv per
    member, the call ``A_i @ x_i`` makes."""
    return np.matmul(A, x[:, :, None])[:, :, 0]


def unit_row(rows: np.ndarray) -> int | None:
    """j when every row is the unit row e_j (the output is one state), else ``None``.

    Then c . x = x_j exactly for finite x, in any summation order and with or without fused
    multiply-adds (the other products are exact zeros), so it is read instead of computed."""
    first = rows[0]
    if not np.all(rows == first) or np.count_nonzero(first) != 1:
        return None
    j = int(np.flatnonzero(first)[0])
    return j if first[j] == 1.0 else None


def _scalar_term(function: str) -> Callable[[float], float]:
    """d_int's f (gain 1) as a float function, as :func:`~.affine_rk4.scalar_internal_term`
    evaluates it (``math``; overflow inf, domain error nan), else the plant's own term."""
    fn = SCALAR_INTERNAL_TERMS.get(function)
    if fn is None:
        term = INTERNAL_TERMS[function]

        def vector_term(v: float) -> float:
            return term(np.array([v]), 0)

        return vector_term
    scalar = fn

    def f(v: float) -> float:
        try:
            return scalar(v)
        except OverflowError:
            return math.inf
        except ValueError:
            return math.nan

    return f


def internal_math(function: str, gain: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Per-member d_int = gain_i f(v_i) with f in ``math`` (continuous mode, as the affine engine)."""
    f = _scalar_term(function)

    def d_int(v: np.ndarray) -> np.ndarray:
        return gain * np.fromiter(map(f, v.tolist()), dtype=float, count=len(v))

    return d_int


def internal_numpy(function: str, gain: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Per-member d_int = gain_i f(v_i) with numpy's f (sampled mode, as ``plant.derivative``)."""
    ufuncs: dict[str, Callable[[np.ndarray], np.ndarray]] = {"exp": np.exp, "tanh": np.tanh, "sin": np.sin}
    fn = ufuncs.get(function)
    if fn is None:
        term = INTERNAL_TERMS[function]

        def d_int(v: np.ndarray) -> np.ndarray:
            return gain * np.array([term(np.array([a]), 0) for a in v.tolist()])

        return d_int
    ufunc = fn

    def d_int_ufunc(v: np.ndarray) -> np.ndarray:
        return gain * ufunc(v)

    return d_int_ufunc


def reaching(controllers: Sequence[Controller]) -> Callable[[np.ndarray], np.ndarray]:
    """The members' switching function s(sigma), vectorised: LESOSMC ``sign`` or ``sat``."""
    kinds = set()
    for c in controllers:
        overridden = "reaching_term" in vars(c) or type(c).reaching_term is not LESOSMC.reaching_term
        if not isinstance(c, LESOSMC) or overridden:
            raise ConfigurationError(
                f"batch: controller {c.name!r} switches with a reaching term the batch engine cannot "
                "vectorise (only LESOSMC sign/sat)"
            )
        kinds.add(c.switching)
    if len(kinds) != 1:
        raise ConfigurationError(f"batch: members switch with different functions {sorted(kinds)}")
    if kinds == {"sign"}:
        return np.sign
    width = np.array([c.boundary_layer for c in controllers])  # type: ignore[attr-defined]

    def sat(s: np.ndarray) -> np.ndarray:
        return np.clip(s / width, -1.0, 1.0)

    return sat


def structure_check(values: Sequence[object], what: str) -> None:
    """``ConfigurationError`` unless every member has the same ``values`` (one structure)."""
    if len(set(values)) != 1:
        raise ConfigurationError(f"batch: the members differ in {what} ({sorted(map(str, set(values)))})")
