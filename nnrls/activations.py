"""The activation functions of the networks and their derivatives (shared by the
feature maps and MEKF's back-propagation)."""

from __future__ import annotations

import numpy as np

from ._validation import FloatArray

__all__ = ["ACTIVATIONS", "activate", "derivative"]

#: The activations an MLP may use.
ACTIVATIONS = ("relu", "sigmoid", "tanh")


def activate(name: str, x: FloatArray) -> FloatArray:
    """The activation `name` of `x` (ValueError for an unknown name)."""
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "sigmoid":
        out: FloatArray = 0.5 * (1.0 + np.tanh(0.5 * x))
        return out
    if name == "tanh":
        return np.tanh(x)
    raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {name!r}")


def derivative(name: str, z: FloatArray, a: FloatArray) -> FloatArray:
    """The derivative of activation `name` at the pre-activation z, given a = f(z)."""
    if name == "relu":
        return (z > 0.0).astype(float)
    if name == "sigmoid":
        return a * (1.0 - a)
    if name == "tanh":
        return 1.0 - a * a
    raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {name!r}")
