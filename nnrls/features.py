r"""Frozen feature maps :math:`\phi(s)`: the numpy forward pass of a trained network.

The semi-adaptable network splits a trained MLP into frozen hidden layers, which give
the features :math:`\phi(s) = [h_L(s), 1]`, and a last linear layer
:math:`\theta` (one row per output) that RLS-PAA adapts online:

.. math::

    \hat x = \theta\, \phi(s) + c(s),

where :math:`c(s)` is an offset that is zero in the paper's configuration (it carries
the output normalisation and the target parameterizations of
:mod:`nnrls.parameterization`). Filtering needs numpy only: torch is never imported here.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import scipy.io
from numpy.typing import NDArray

from ._validation import FloatArray, check_int, check_magnitude, reject_non_real
from .activations import activate
from .data.windows import lead_frames
from .parameterization import (
    Inputs,
    Targets,
    check_parameterization,
    input_width,
    target_offset,
    transform_inputs,
)

__all__ = ["AUTHORS_NETWORKS", "AffineFeatureMap", "FeatureMap", "MLPFeatureMap"]

Activation = Literal["relu", "sigmoid", "tanh"]

#: data set -> (folder, file suffix) of the authors' pretrained weights.
AUTHORS_NETWORKS = {
    "kinect": ("Human-Motion-Prediction/data2", ""),
    "cmu": ("Human-Motion-Prediction/para/param_cmu", "_cmu"),
    "tv": ("Human-Motion-Prediction/para/para_fake/time_uniform", "_time_uniform"),
    "ti": ("Human-Motion-Prediction/para/para_fake/axis_uniform", "_axis_uniform"),
}


class FeatureMap:
    r"""Interface of a feature map: ``phi``, ``offset``, ``initial_theta``, ``forward``.

    Attributes
    ----------
    n_inputs : int
        Length of the input :math:`s_k` (3N + 2).
    n_features : int
        Length of :math:`\phi(s_k)` (trailing 1 included).
    n_outputs : int
        Length of the forecast (3L).
    n_past : int
        History length N of the windows the map was built for.
    leads : tuple of int
        The lead times of the outputs, in frames (default 1..L: the paper's horizon).
    horizon : int
        The farthest lead time (M = L for the paper's 1..M).
    """

    n_inputs: int
    n_features: int
    n_outputs: int
    n_past: int
    #: the lead times of the outputs (None: 1..n_outputs/3)
    lead_times: tuple[int, ...] | None = None

    @property
    def leads(self) -> tuple[int, ...]:
        """The lead times of the outputs, in frames ahead."""
        if self.lead_times is not None:
            return tuple(self.lead_times)
        return tuple(range(1, self.n_outputs // 3 + 1))

    @property
    def horizon(self) -> int:
        """The farthest lead time of the forecast (M for the paper's 1..M)."""
        return self.leads[-1]

    def _check(self, s: Any) -> tuple[FloatArray, bool]:
        arr = np.asarray(s, dtype=float)
        single = arr.ndim == 1
        arr2 = arr[None, :] if single else arr
        if arr2.ndim != 2 or arr2.shape[1] != self.n_inputs:
            raise ValueError(
                f"s must have shape ({self.n_inputs},) or (batch, {self.n_inputs}), "
                f"got {arr.shape}"
            )
        if not np.isfinite(arr2).all():
            raise ValueError("s must be finite (no NaN or inf)")
        return arr2, single

    def _features(self, s: FloatArray) -> FloatArray:
        raise NotImplementedError

    def _offset(self, s: FloatArray) -> FloatArray:
        return np.zeros((s.shape[0], self.n_outputs))

    def phi(self, s: Any) -> FloatArray:
        """Features of one input (n_inputs,) -> (n_features,), or of a batch (B, ...)."""
        arr, single = self._check(s)
        out = self._features(arr)
        return out[0] if single else out

    def offset(self, s: Any) -> FloatArray:
        """The offset c(s) added to ``theta @ phi(s)`` (zeros in the paper's setting)."""
        arr, single = self._check(s)
        out = self._offset(arr)
        return out[0] if single else out

    def initial_theta(self) -> FloatArray:
        """The offline last layer, (n_outputs, n_features)."""
        raise NotImplementedError

    def forward(self, s: Any, theta: FloatArray | None = None) -> FloatArray:
        """The network's output ``theta @ phi(s) + c(s)`` (offline theta by default)."""
        th = self.initial_theta() if theta is None else theta
        arr, single = self._check(s)
        out: FloatArray = self._features(arr) @ th.T + self._offset(arr)
        return out[0] if single else out


def _weight(name: str, value: Any) -> FloatArray:
    """A network array: real, finite, of magnitude at most MAX_MAGNITUDE."""
    reject_non_real(name, value)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array") from exc
    check_magnitude(name, arr)
    return arr


@dataclass
class MLPFeatureMap(FeatureMap):
    """The frozen hidden layers of an MLP and its offline last layer.

    Parameters
    ----------
    hidden : sequence of (W, b)
        Hidden layers, ``h = act(h_prev @ W + b)`` with W of shape (in, out).
    last : (W, b)
        The output layer, W (n_hidden, n_outputs), b (n_outputs,).
    activation : {"relu", "sigmoid", "tanh"}
    input_mean, input_scale : array_like, optional
        Inputs are standardised as ``(s - mean) / scale`` before the first layer.
    output_mean, output_scale : array_like, optional
        Outputs are ``scale * y + mean`` (folded into theta and the offset).
    inputs : {"absolute", "relative", "both"}
        What the first layer sees of the window (:mod:`nnrls.parameterization`).
    targets : {"absolute", "offset", "residual"}
        What the network predicts: the positions, their offset from the last one, or the
        residual of constant-velocity extrapolation (folded into :meth:`offset`).
    n_past : int
        History length N.
    meta : dict
        Free-form metadata (architecture, data set, training configuration, ...).

    Examples
    --------
    >>> W1, b1 = np.eye(2), np.zeros(2)
    >>> fmap = MLPFeatureMap([(W1, b1)], (np.ones((2, 1)), np.zeros(1)))
    >>> fmap.phi([1.0, -2.0])
    array([1., 0., 1.])
    >>> fmap.forward([1.0, -2.0])
    array([1.])
    """

    hidden: Sequence[tuple[FloatArray, FloatArray]]
    last: tuple[FloatArray, FloatArray]
    activation: Activation = "relu"
    input_mean: FloatArray | None = None
    input_scale: FloatArray | None = None
    output_mean: FloatArray | None = None
    output_scale: FloatArray | None = None
    inputs: Inputs = "absolute"
    targets: Targets = "absolute"
    n_past: int = 3
    meta: dict[str, Any] = field(default_factory=dict)
    lead_times: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        def weights(name: str, W: Any, b: Any) -> tuple[FloatArray, FloatArray]:
            Wa, ba = _weight(f"{name} W", W), _weight(f"{name} b", b).ravel()
            if Wa.ndim != 2:
                raise ValueError(f"{name} W must be a matrix, got shape {Wa.shape}")
            return Wa, ba

        self.hidden = [weights(f"hidden layer {i}", W, b) for i, (W, b) in enumerate(self.hidden)]
        self.last = weights("last layer", *self.last)
        for name in ("input_mean", "input_scale", "output_mean", "output_scale"):
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, _weight(name, v))
        for name in ("input_scale", "output_scale"):
            v = getattr(self, name)
            if v is not None and not (np.abs(v) > 0).all():
                raise ValueError(f"{name} must be nonzero (it divides or scales the values)")
        check_parameterization(self.n_past, self.inputs, self.targets)
        prev = self.hidden[0][0].shape[0] if self.hidden else self.last[0].shape[0]
        if self.inputs == "absolute":
            self.n_inputs = prev
        else:
            self.n_inputs = 3 * self.n_past + 2
            if prev != input_width(self.n_past, self.inputs):
                raise ValueError(
                    f"inputs={self.inputs!r} with n_past={self.n_past} feeds "
                    f"{input_width(self.n_past, self.inputs)} values, the first layer takes "
                    f"{prev}"
                )
        for i, (Wh, bh) in enumerate(self.hidden):
            if Wh.shape[0] != prev or bh.shape != (Wh.shape[1],):
                raise ValueError(f"hidden layer {i}: W {Wh.shape} and b {bh.shape} do not chain")
            prev = Wh.shape[1]
        if self.last[0].shape[0] != prev or self.last[1].shape != (self.last[0].shape[1],):
            raise ValueError(f"last layer W {self.last[0].shape} does not follow width {prev}")
        self.n_features = prev + 1
        self.n_outputs = self.last[0].shape[1]
        activate(self.activation, np.zeros(1))
        if self.targets != "absolute" and self.n_outputs % 3:
            raise ValueError(f"targets={self.targets!r} needs 3M outputs")
        if self.lead_times is not None:
            self.lead_times = lead_frames(list(self.lead_times))
            if 3 * len(self.lead_times) != self.n_outputs:
                raise ValueError(
                    f"lead_times {list(self.lead_times)} need {3 * len(self.lead_times)} "
                    f"outputs, the last layer has {self.n_outputs}"
                )

    def network_input(self, s: Any) -> FloatArray:
        """What the first layer reads: the window(s) transformed (``inputs``) and
        normalised, (B, width) for a batch or (width,) for one window."""
        arr, single = self._check(s)
        h = self._network_input(arr)
        return h[0] if single else h

    def _network_input(self, s: FloatArray) -> FloatArray:
        h = transform_inputs(s, self.n_past, self.inputs)
        if self.input_mean is not None:
            h = h - self.input_mean
        if self.input_scale is not None:
            h = h / self.input_scale
        return h

    def _features(self, s: FloatArray) -> FloatArray:
        h = self._network_input(s)
        for W, b in self.hidden:
            h = activate(self.activation, h @ W + b)
        return np.column_stack([h, np.ones(h.shape[0])])

    def _offset(self, s: FloatArray) -> FloatArray:
        out = np.zeros((s.shape[0], self.n_outputs))
        if self.output_mean is not None:
            out += self.output_mean
        if self.targets != "absolute":
            out += target_offset(s, self.n_past, self.n_outputs, self.targets, self.leads)
        return out

    def initial_theta(self) -> FloatArray:
        """``[W; b]^T`` of the output layer, scaled back to output units."""
        W, b = self.last
        theta = np.column_stack([W.T, b])
        if self.output_scale is not None:
            theta = theta * np.asarray(self.output_scale, dtype=float)[:, None]
        return theta

    def dead_units(self, S: Any) -> NDArray[np.intp]:
        """Indices of last-hidden-layer units that are zero on every row of S."""
        phi = self.phi(S)
        return np.flatnonzero(np.all(phi[:, :-1] == 0.0, axis=0))

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write one ``.npz`` file: the arrays and a JSON string of metadata."""
        arrays: dict[str, Any] = {}
        for i, (W, b) in enumerate(self.hidden):
            arrays[f"hidden{i}_W"], arrays[f"hidden{i}_b"] = W, b
        arrays["last_W"], arrays["last_b"] = self.last
        for name in ("input_mean", "input_scale", "output_mean", "output_scale"):
            value = getattr(self, name)
            if value is not None:
                arrays[name] = np.asarray(value, dtype=float)
        header = {
            "format": "nnrls-mlp-1",
            "n_hidden_layers": len(self.hidden),
            "activation": self.activation,
            "inputs": self.inputs,
            "targets": self.targets,
            "n_past": self.n_past,
            "meta": self.meta,
        }
        if self.lead_times is not None:
            header["lead_times"] = list(self.lead_times)
        arrays["header"] = np.array(json.dumps(header))
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez(p, **arrays)
        return p

    @classmethod
    def load(cls, path: str | Path) -> MLPFeatureMap:
        """Read a file written by :meth:`save` (no torch needed).

        Raises ValueError naming the file when it is not a readable nnrls network file
        (truncated, empty, another format) or holds non-finite weights.
        """
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                header = json.loads(str(z["header"]))
                if not isinstance(header, dict) or header.get("format") != "nnrls-mlp-1":
                    raise ValueError("not an nnrls network file")
                hidden = [
                    (np.array(z[f"hidden{i}_W"]), np.array(z[f"hidden{i}_b"]))
                    for i in range(int(header["n_hidden_layers"]))
                ]
                last = (np.array(z["last_W"]), np.array(z["last_b"]))
                opt = {
                    k: (np.array(z[k]) if k in z.files else None)
                    for k in ("input_mean", "input_scale", "output_mean", "output_scale")
                }
        except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{p} is not a readable nnrls network file: {exc}") from exc
        arrays = [a for pair in hidden for a in pair] + list(last)
        arrays += [v for v in opt.values() if v is not None]
        if not all(np.issubdtype(a.dtype, np.number) and np.isfinite(a).all() for a in arrays):
            raise ValueError(f"{p} holds non-finite or non-numeric weights")
        try:
            return cls(
                hidden,
                last,
                header["activation"],
                **opt,
                inputs=header.get("inputs", "absolute"),
                targets=header.get("targets", "offset" if header.get("residual") else "absolute"),
                n_past=int(header["n_past"]),
                meta=dict(header["meta"]),
                lead_times=(
                    None
                    if header.get("lead_times") is None
                    else tuple(int(v) for v in header["lead_times"])
                ),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{p} is not a valid nnrls network file: {exc}") from exc

    @classmethod
    def from_authors(cls, name: str) -> MLPFeatureMap:
        """The authors' pretrained network for "kinect", "cmu", "tv" or "ti".

        Forward pass ``h1 = relu(s W1 + b1)``, ``h2 = relu(h1 W2 + b2)``,
        ``y = h2 W3 + b3`` (float32 weights, evaluated in float64).
        """
        from .data.directory import find_file

        if name not in AUTHORS_NETWORKS:
            raise ValueError(f"name must be one of {sorted(AUTHORS_NETWORKS)}, got {name!r}")
        folder, suffix = AUTHORS_NETWORKS[name]

        def get(var: str) -> FloatArray:
            mat = scipy.io.loadmat(find_file(f"{folder}/{var}{suffix}.mat"))
            return np.asarray(mat[var], dtype=float)

        hidden = [(get("weights1"), get("biases1")), (get("weights2"), get("biases2"))]
        return cls(
            hidden,
            (get("weights3"), get("biases3")),
            "relu",
            meta={"source": f"authors' pretrained network ({name})", "dataset": name},
        )


class AffineFeatureMap(FeatureMap):
    r"""Features that are the input itself, :math:`\phi(s) = [s, 1]` (or s if it ends in 1).

    For linear-in-input models: RLS-PAA on this map is an adaptive linear predictor.

    Examples
    --------
    >>> fm = AffineFeatureMap(n_inputs=2, n_outputs=1)
    >>> fm.phi([3.0, 4.0])
    array([3., 4., 1.])
    """

    def __init__(
        self,
        n_inputs: int,
        n_outputs: int,
        *,
        append_one: bool = True,
        theta: Any = None,
        n_past: int | None = None,
        lead_times: Sequence[int] | None = None,
    ) -> None:
        self.n_inputs = check_int("n_inputs", n_inputs)
        self.n_outputs = check_int("n_outputs", n_outputs)
        if lead_times is not None:
            self.lead_times = lead_frames(list(lead_times))
            if 3 * len(self.lead_times) != self.n_outputs:
                raise ValueError(
                    f"lead_times {list(self.lead_times)} need {3 * len(self.lead_times)} "
                    f"outputs, got n_outputs={self.n_outputs}"
                )
        self.n_past = (
            max((n_inputs - 2) // 3, 1) if n_past is None else check_int("n_past", n_past)
        )
        self.append_one = append_one
        self.n_features = n_inputs + (1 if append_one else 0)
        shape = (n_outputs, self.n_features)
        self.theta = np.zeros(shape) if theta is None else _weight("theta", theta)
        if self.theta.shape != shape:
            raise ValueError(f"theta must have shape {shape}, got {self.theta.shape}")

    def fit(self, S: Any, X: Any, ridge: float = 1e-8) -> AffineFeatureMap:
        """Set theta to the (ridge-regularised) least-squares fit of X on the features."""
        Phi = self.phi(S)
        Xa = np.asarray(X, dtype=float)
        A = Phi.T @ Phi + ridge * len(Phi) * np.eye(self.n_features)
        self.theta = np.linalg.solve(A, Phi.T @ Xa).T
        return self

    def _features(self, s: FloatArray) -> FloatArray:
        if self.append_one:
            return np.column_stack([s, np.ones(s.shape[0])])
        return s.copy()

    def initial_theta(self) -> FloatArray:
        """The linear layer: zeros unless set or fitted (:meth:`fit`)."""
        return self.theta.copy()
