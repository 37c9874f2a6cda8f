"""Checks of the predictors' arguments (positions, covariance scales, covariance blocks)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import (
    FloatArray,
    as_covariance,
    as_finite_array,
    check_magnitude,
    reject_non_real,
)

__all__ = ["as_covariance_blocks", "as_position", "as_scales"]


def as_position(value: Any) -> FloatArray | None:
    """A validated position (3,), or None for a missing frame (None or any NaN)."""
    if value is None:
        return None
    if not (type(value) is np.ndarray and value.dtype.kind == "f"):  # the usual: no scan
        reject_non_real("position", value)
    try:
        p = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"position must be a numeric array of shape (3,), got {type(value).__name__}"
        ) from exc
    if p.shape != (3,):
        raise ValueError(f"position must have shape (3,), got shape {p.shape}")
    if np.isinf(p).any():
        raise ValueError("position must not be infinite (a missing frame is None or NaN)")
    if np.isnan(p).any():
        return None
    check_magnitude("position", p)
    return p


def as_scales(name: str, value: Any, n: int) -> FloatArray:
    """`n` covariance scales: real, finite, positive and at most :data:`MAX_MAGNITUDE`.

    >>> as_scales("scales", [1, 2.5], 2)
    array([1. , 2.5])
    """
    c = as_finite_array(name, value, (n,))
    if not (c > 0).all():
        raise ValueError(f"{name} must be positive, got {c.tolist()}")
    return c


def as_covariance_blocks(name: str, value: Any, shape: tuple[int, ...]) -> FloatArray:
    """A stack of covariance matrices of `shape` (..., d, d), each symmetric positive
    semi-definite, finite and at most :data:`MAX_MAGNITUDE`."""
    C = as_finite_array(name, value, shape)
    d = shape[-1]
    for idx in np.ndindex(*shape[:-2]):
        as_covariance(f"{name}[{', '.join(map(str, idx))}]", C[idx], d)
    return C
