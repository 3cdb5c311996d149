"""Exceptions of the control core.

Every error names the culprit (a matrix, a YAML field, a controller name) in its message, so a
user sees one clear line instead of a NaN appearing many steps later.
"""

from __future__ import annotations

import numpy as np


class ConfigurationError(ValueError):
    """A model, design or scenario input is invalid; the message names the field."""


class DesignError(ValueError):
    """A design step (placement, zeros, compensator synthesis) cannot be carried out."""


def as_matrix(value: object, name: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    """Return ``value`` as a finite float matrix of the given shape, or raise naming ``name``.

    ``None`` in ``shape`` accepts any size along that axis. A flat list is read as a row when
    the shape asks for one row and as a column when it asks for one column.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name}: not a numeric matrix ({exc})") from None
    rows, cols = shape
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(1, -1) if rows == 1 else arr.reshape(-1, 1)
    if arr.ndim != 2:
        raise ConfigurationError(f"{name}: expected a 2-D matrix, got {arr.ndim} dimensions")
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        want = f"({rows if rows is not None else 'any'}, {cols if cols is not None else 'any'})"
        raise ConfigurationError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name}: contains non-finite entries")
    return arr


def as_finite_float(value: object, name: str) -> float:
    """Return ``value`` as a finite float, or raise naming ``name``."""
    if isinstance(value, bool):
        raise ConfigurationError(f"{name}: expected a number, got a boolean")
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(out):
        raise ConfigurationError(f"{name}: must be finite, got {out}")
    return out
