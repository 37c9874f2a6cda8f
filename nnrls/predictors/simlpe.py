r"""siMLPe for the whole body, run in numpy: the static network and its adaptable last layer.

siMLPe (Guo, Du, Ye, Chen, Qian and Huang, "Back to MLP: A Simple Baseline for Human
Motion Prediction", WACV 2023; official code ``github.com/dulucas/siMLPe``) forecasts a
whole body from the last N poses with a DCT along time and fully connected layers:

.. math::

    Z_0 = (C_N X) W_{in}^T + b_{in}, \qquad
    Y_{b} = Y_{b-1} + \mathrm{LN}(Y_{b-1} W_b^T + b_b)\ \ (b = 1..B), \qquad
    \hat X = X_N + C_H^{-1} (Y_B W_{out}^T + b_{out})^T,

with :math:`X` (N, 3J) the window relative to the centroid of its last pose, :math:`C_N`
the orthonormal DCT-II of length N, a spatial FC (:math:`W_{in}`, 3J x 3J), B temporal FC
blocks (:math:`W_b`, N x N along time, layer normalisation over the 3J coordinates, a
residual), and a temporal last layer :math:`W_{out}` (H x N) to the DCT coefficients of
the H = h_L future frames, an inverse DCT and a residual to the last observed pose. The
weights come from :func:`nnrls.training_simlpe.train_simlpe` (torch, offline); here they
are plain arrays (:class:`SiMLPeWeights`) and the forward pass is numpy.

The forecast of coordinate d at lead time h is linear in the last layer,
:math:`\hat x_d(k+h) = \theta_h\,\phi_d + x_{N,d}` with :math:`\phi_d = [Y_{B,d}, 1]`
(N + 1 features: coordinate d's row of the last block) and
:math:`\theta = C_H^{-1}[h_1..h_L]\,[W_{out}\ b_{out}]` (L x (N + 1)), the same for every
coordinate offline. :class:`SiMLPeRLSPredictor` adapts one copy of :math:`\theta` per
coordinate online with an :class:`~nnrls.filters.RLSPAABank` (3J filters of L outputs and
N + 1 features: the Kronecker model of the paper, as every coordinate's L forecasts share
its features) with the MSEE, the rest of the network frozen.

Examples
--------
>>> C = dct_matrix(5)
>>> bool(np.allclose(C @ C.T, np.eye(5)))
True
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import (
    FloatArray,
    as_finite_array,
    check_int,
    check_magnitude,
    reject_non_real,
)
from ..data.body import check_body_set
from ..data.windows import Leads, lead_frames
from ..filters import RLSPAABank
from .base import residual_covariance
from .body import BodyPredictor, _scalar_gain
from .checks import as_covariance_blocks, as_scales

__all__ = ["SiMLPePredictor", "SiMLPeRLSPredictor", "SiMLPeWeights", "dct_matrix", "windows"]

#: layer normalisation's epsilon (the official code's)
LN_EPS = 1e-5


def dct_matrix(n: int) -> FloatArray:
    """The orthonormal DCT-II matrix of length `n` (its inverse is its transpose).

    ``C[k, i] = w_k cos(pi (i + 1/2) k / n)``, ``w_0 = sqrt(1/n)``, else ``sqrt(2/n)``,
    as siMLPe's ``get_dct_matrix``.

    >>> bool(np.allclose(dct_matrix(4)[0], 0.5))
    True
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    k = np.arange(n)[:, None]
    i = np.arange(n)[None, :]
    C = np.sqrt(2.0 / n) * np.cos(np.pi * (i + 0.5) * k / n)
    C[0] = np.sqrt(1.0 / n)
    out: FloatArray = C
    return out


@lru_cache(maxsize=16)
def _dct(n: int) -> FloatArray:
    C = dct_matrix(n)
    C.setflags(write=False)
    return C


@dataclass(frozen=True, eq=False)
class SiMLPeWeights:
    """The arrays of a trained siMLPe (see the module); B blocks, D = 3J coordinates.

    Attributes
    ----------
    w_in, b_in : (D, D), (D,)
        The spatial FC.
    w_blocks, b_blocks : (B, N, N), (B, N)
        The temporal FCs of the blocks.
    ln_alpha, ln_beta : (B, D)
        Their layer normalisations' scales and shifts.
    w_out, b_out : (H, N), (H,)
        The temporal last layer (DCT coefficients of H = h_L future frames).
    leads : (L,) int
        The lead times in frames (h_L = H).
    """

    w_in: FloatArray
    b_in: FloatArray
    w_blocks: FloatArray
    b_blocks: FloatArray
    ln_alpha: FloatArray
    ln_beta: FloatArray
    w_out: FloatArray
    b_out: FloatArray
    leads: np.ndarray
    _alpha3: FloatArray = field(init=False, repr=False, compare=False)
    _beta3: FloatArray = field(init=False, repr=False, compare=False)
    _theta: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for f in _saved(self):  # numbers only (a list, None, text, bool, complex refused)
            a = getattr(self, f.name)
            reject_non_real(f.name, a)
            if f.name == "leads" and isinstance(a, list | tuple):
                a = np.asarray(a)
                object.__setattr__(self, "leads", a)
            if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
                raise TypeError(f"{f.name} must be a numeric numpy array, got {type(a).__name__}")
        dims = [getattr(self, k).ndim for k in ("w_in", "w_blocks", "w_out")]
        if dims != [2, 3, 2]:
            raise ValueError(f"w_in, w_blocks, w_out must be 2-, 3- and 2-D, got {dims}-D")
        D, B, N = self.w_in.shape[0], self.w_blocks.shape[0], self.w_out.shape[1]
        H = self.w_out.shape[0]
        want = {"w_in": (D, D), "b_in": (D,), "w_blocks": (B, N, N), "b_blocks": (B, N),
                "ln_alpha": (B, D), "ln_beta": (B, D), "w_out": (H, N), "b_out": (H,)}  # fmt: skip
        for name, shape in want.items():
            a = getattr(self, name)
            as_finite_array(name, a, shape)  # finite, of magnitude at most 1e30
        if D % 3:
            raise ValueError(f"w_in must be 3J x 3J, got {D}")
        if self.leads.dtype.kind not in "iu" or self.leads.ndim != 1:
            raise TypeError(
                f"leads must be a 1-D integer array, got {self.leads.dtype} {self.leads.shape}"
            )
        leads = lead_frames(tuple(int(h) for h in self.leads))
        if leads[-1] != H:
            raise ValueError(f"the farthest lead time must be H={H}, got {leads[-1]}")
        object.__setattr__(self, "_alpha3", self.ln_alpha[:, None, :, None])
        object.__setattr__(self, "_beta3", self.ln_beta[:, None, :, None])
        rows = _dct(H).T[np.asarray(self.leads) - 1]  # inverse DCT rows at the leads
        object.__setattr__(self, "_theta", rows @ np.column_stack([self.w_out, self.b_out]))

    @property
    def n_past(self) -> int:
        """N, the frames of the window."""
        return int(self.w_out.shape[1])

    @property
    def n_joints(self) -> int:
        """J."""
        return int(self.w_in.shape[0]) // 3

    @property
    def n_parameters(self) -> int:
        """Trainable parameters (the DCT matrices are fixed)."""
        return int(sum(getattr(self, f.name).size for f in _saved(self) if f.name != "leads"))

    def last_layer(self) -> FloatArray:
        r"""The offline :math:`\theta` (L, N + 1) of the module."""
        out: FloatArray = self._theta.copy()
        return out

    def features(self, windows: Any) -> tuple[FloatArray, FloatArray]:
        """``(phi, last)`` of windows (B, N, J, 3): phi (B, D, N + 1), last pose (B, D)."""
        P = np.asarray(windows, dtype=float)
        N, J = self.n_past, self.n_joints
        if P.ndim != 4 or P.shape[1:] != (N, J, 3):
            raise ValueError(f"windows must have shape (B, {N}, {J}, 3), got {P.shape}")
        B, D = P.shape[0], 3 * J
        c = P[:, -1].mean(axis=1)  # centroid of the last pose
        X = (P - c[:, None, None, :]).reshape(B, N, D)
        Z = np.matmul(_dct(N), X)  # (B, N, D): DCT along time
        Y = (Z @ self.w_in.T + self.b_in).transpose(0, 2, 1)  # spatial FC -> (B, D, N)
        inv_d = 1.0 / D
        for W, b, a, s in zip(
            self.w_blocks, self.b_blocks, self._alpha3, self._beta3, strict=True
        ):
            U = Y @ W.T + b  # temporal FC
            U -= U.sum(axis=1, keepdims=True) * inv_d  # layer norm over the coordinates
            var = (U * U).sum(axis=1, keepdims=True) * inv_d
            U /= np.sqrt(var + LN_EPS)
            U *= a
            U += s
            Y = Y + U
        phi: FloatArray = np.concatenate([Y, np.ones((B, 3 * J, 1))], axis=2)
        last: FloatArray = P[:, -1].reshape(B, 3 * J)
        return phi, last

    def forward(self, windows: Any) -> FloatArray:
        """Forecasts (B, J, 3L) of windows (B, N, J, 3) (lead-major, then x, y, z)."""
        phi, last = self.features(windows)
        out = phi @ self.last_layer().T + last[:, :, None]  # (B, D, L)
        B, D, L = out.shape
        res: FloatArray = (
            out.reshape(B, D // 3, 3, L).transpose(0, 1, 3, 2).reshape(B, D // 3, 3 * L)
        )
        return res

    def save(self, path: str | Path) -> None:
        """Write the arrays to an ``.npz`` file."""
        np.savez(Path(path), **{f.name: getattr(self, f.name) for f in _saved(self)})

    @classmethod
    def load(cls, path: str | Path) -> SiMLPeWeights:
        """Read :meth:`save`'s file."""
        try:
            with np.load(Path(path)) as z:
                return cls(**{f.name: np.array(z[f.name]) for f in _saved(cls)})
        except (KeyError, OSError, EOFError, ValueError, TypeError) as exc:
            raise ValueError(f"{path} is not a siMLPe weights file ({exc})") from exc


def _saved(obj: Any) -> list[Any]:
    return [f for f in fields(obj) if f.init]


def windows(
    trials: Any, n_past: int, leads: Leads, stride: int = 1
) -> tuple[FloatArray, FloatArray]:
    """Whole-body windows ``(P, Y)`` of complete frames: P (S, N, J, 3) the past, Y
    (S, h_L, J, 3) the frames 1..h_L after it, every `stride`-th frame."""
    H = lead_frames(leads)[-1]
    check_body_set("trials", trials)
    check_int("n_past", n_past)
    check_int("stride", stride)
    Ps, Ys = [], []
    for tr in trials:
        X = np.asarray(tr.positions, dtype=float)
        ok = np.isfinite(X).all(axis=(1, 2))
        for k in range(n_past - 1, X.shape[0] - H, stride):
            if ok[k - n_past + 1 : k + H + 1].all():
                Ps.append(X[k - n_past + 1 : k + 1])
                Ys.append(X[k + 1 : k + H + 1])
    if not Ps:
        raise ValueError(f"no complete windows of n_past={n_past} and {H} frames ahead")
    return np.stack(Ps), np.stack(Ys)


def _per_joint_blocks(E: FloatArray, J: int, L: int) -> FloatArray:
    """Residual 3 x 3 covariances per joint and lead, (J, L, 3, 3), of errors (S, J, 3L)."""
    e = E.reshape(-1, J, L, 3)
    C = np.einsum("sjla,sjlb->jlab", e, e) / e.shape[0]
    out: FloatArray = 0.5 * (C + C.transpose(0, 1, 3, 2)) + 1e-10 * np.eye(3)
    return out


class _SiMLPeBase(BodyPredictor):
    def __init__(self, weights: SiMLPeWeights) -> None:
        if not isinstance(weights, SiMLPeWeights):
            raise TypeError(f"weights must be SiMLPeWeights, got {type(weights).__name__}")
        super().__init__(n_past=weights.n_past, horizon=tuple(int(h) for h in weights.leads))
        self.weights = weights
        self._theta0 = weights.last_layer()
        self._given: dict[int, tuple[FloatArray, FloatArray, np.ndarray]] = {}

    def run_trial(self, positions: Any, label: int = 0, features: Any = None) -> Any:
        """As :meth:`BodyPredictor.run_trial`, for trials of the network's J joints;
        `features`: :meth:`precompute`'s output for these positions (to share it)."""
        reject_non_real("positions", positions)
        try:
            shape = np.shape(positions)
        except ValueError as exc:  # a ragged list
            raise TypeError("positions must be an array of numbers of shape (T, J, 3)") from exc
        if features is not None and not isinstance(features, dict):
            raise TypeError(f"features must be precompute()'s dict, got {type(features).__name__}")
        J = self.weights.n_joints
        if len(shape) == 3 and shape[1] != J:
            raise ValueError(f"positions must have {J} joints (the network's), got {shape[1]}")
        self._given = self._check_features(features) if features is not None else {}
        try:
            return super().run_trial(positions, label)
        finally:
            self._given = {}

    def _check_features(self, features: dict[Any, Any]) -> dict[int, Any]:
        """`features` as :meth:`precompute` makes them, or a ValueError/TypeError naming
        the first entry that is not (its frame, and the shape expected)."""
        N, J = self.n_past, self.weights.n_joints
        phi0, last0 = self.weights.features(np.zeros((1, N, J, 3)))
        out = {}
        for k, v in features.items():
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
                raise TypeError(f"features: the keys must be frame numbers, got {k!r}")
            if not isinstance(v, tuple) or len(v) != 3:
                raise TypeError(f"features[{k}] must be a tuple (phi, last, ok) of precompute()")
            for name, a, want in (("phi", v[0], phi0[0].shape), ("last", v[1], last0[0].shape),
                                  ("ok", v[2], (J,))):  # fmt: skip
                if np.shape(a) != want:
                    raise ValueError(
                        f"features[{k}]: {name} must have shape {want} (precompute()'s), got "
                        f"{np.shape(a)}"
                    )
            if np.asarray(v[2]).dtype != bool:
                raise TypeError(f"features[{k}]: ok must be a boolean array of shape ({J},)")
            check_magnitude(f"features[{k}]", np.asarray(v[0], dtype=float))
            check_magnitude(f"features[{k}]", np.asarray(v[1], dtype=float))
            out[int(k)] = v
        return out

    def precompute(self, positions: Any) -> dict[int, tuple[FloatArray, FloatArray, np.ndarray]]:
        """The features of every frame of a trial without missing frames, in one batched
        call (each from its own window only: causal); empty if a frame is missing."""
        reject_non_real("positions", positions)
        P = np.asarray(positions, dtype=float)
        N = self.n_past
        if P.ndim != 3 or not np.isfinite(P).all() or P.shape[0] < N:
            return {}
        check_magnitude("positions", P)
        idx = np.arange(N - 1, P.shape[0])
        phi, last = self.weights.features(np.stack([P[k - N + 1 : k + 1] for k in idx]))
        ok = np.ones(P.shape[1], dtype=bool)
        return {int(k): (phi[i], last[i], ok) for i, k in enumerate(idx)}

    def _same_joints(self, train: Any) -> None:
        J = self.weights.n_joints
        if train[0].positions.shape[1] != J:
            raise ValueError(
                f"train has {train[0].positions.shape[1]} joints, the network {J}: fit on "
                "trials of the skeleton it was trained on"
            )

    def _features(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """phi (D, N+1), last pose (D,) and the joints whose window is finite (J,)."""
        if k in self._given:
            return self._given[k]
        w = P[k - self.n_past + 1 : k + 1]
        ok: np.ndarray = np.asarray(np.isfinite(w).all(axis=(0, 2)))
        if not ok.all():  # a joint not yet seen: at the centroid, no forecast (NaN)
            w = np.where(ok[None, :, None], w, np.nanmean(w[-1][ok], axis=0) if ok.any() else 0.0)
        phi, last = self.weights.features(w[None])
        return phi[0], last[0], ok

    def _layout(self, out: FloatArray, ok: np.ndarray) -> FloatArray:
        """(D, L) per coordinate and lead -> (J, 3L), NaN where not ok."""
        D, L = out.shape
        res: FloatArray = out.reshape(D // 3, 3, L).transpose(0, 2, 1).reshape(D // 3, 3 * L)
        res[~ok] = np.nan
        return res


class SiMLPePredictor(_SiMLPeBase):
    """siMLPe, static (see the module), with the 3 x 3 covariance of its training
    residuals per joint and lead time (:meth:`fit`, or `cov` (J, L, 3, 3))."""

    name = "simlpe"

    def __init__(self, weights: SiMLPeWeights, *, cov: Any = None) -> None:
        super().__init__(weights)
        want = (weights.n_joints, self.n_leads, 3, 3)
        self.cov = None if cov is None else as_covariance_blocks("cov", cov, want)

    def fit(self, train: Any) -> SiMLPePredictor:
        """The residual covariances of the network on the training windows."""
        self._same_joints(train)
        P, Y = windows(train, self.n_past, self.leads)
        leads = np.asarray(self.leads)
        J = self.weights.n_joints
        truth = Y[:, leads - 1].transpose(0, 2, 1, 3).reshape(len(P), J, 3 * self.n_leads)
        self.cov = _per_joint_blocks(truth - self.weights.forward(P), J, self.n_leads)
        return self

    def _start(self, label: int, n_joints: int) -> None:
        if self.cov is None:
            raise ValueError("cov is not set: pass cov= or call fit(train) first")

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        return None

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        phi, last, ok = self._features(k, P)
        out = phi @ self._theta0.T + last[:, None]
        cov = self.cov
        if cov is None:  # pragma: no cover - checked in _start
            raise ValueError("call fit")
        return self._layout(out, ok), cov


class SiMLPeRLSPredictor(_SiMLPeBase):
    """siMLPe with its last layer adapted online by RLS-PAA with the MSEE (see the module).

    Parameters
    ----------
    weights : SiMLPeWeights
    F0 : float
        Initial gain of every coordinate's filter.
    var_w : array_like (3J, L, L), optional
        Measurement noise per coordinate; :meth:`fit` sets it from the training residuals.
    scales : array_like (L,), optional
        Per-lead covariance calibration (ones by default).
    reset : {"trial", "keep"}
        Restart the filters at each trial, or keep adapting across trials.
    **options
        Other fields of :class:`~nnrls.filters.RLSPAAConfig` (``lam1``, ...).
    """

    name = "simlpe-rls"

    def __init__(
        self,
        weights: SiMLPeWeights,
        *,
        F0: float = 1.0,
        var_w: Any = None,
        scales: Any = None,
        reset: str = "trial",
        **options: Any,
    ) -> None:
        super().__init__(weights)
        if reset not in ("trial", "keep"):
            raise ValueError(f"reset must be 'trial' or 'keep', got {reset!r}")
        from ..filters import RLSPAAConfig

        self.F0 = _scalar_gain(F0)
        self.reset, self.options = reset, dict(options)
        RLSPAAConfig.build(None, **self.options)  # the bank's options, checked now
        L, D = self.n_leads, 3 * weights.n_joints
        self.W0 = None if var_w is None else as_covariance_blocks("var_w", var_w, (D, L, L))
        self.scales = np.ones(L) if scales is None else as_scales("scales", scales, L)
        self.theta0 = weights.last_layer()
        self.bank: RLSPAABank | None = None

    def fit(self, train: Any) -> SiMLPeRLSPredictor:
        """W per coordinate: the network's L x L residual covariance on the training
        windows (every other frame)."""
        self._same_joints(train)
        P, Y = windows(train, self.n_past, self.leads, stride=2)
        phi, last = self.weights.features(P)
        out = phi @ self.theta0.T + last[:, :, None]  # (S, D, L)
        truth = Y[:, np.asarray(self.leads) - 1].reshape(len(P), self.n_leads, -1)
        E = truth.transpose(0, 2, 1) - out  # (S, D, L)
        self.W0 = np.stack([residual_covariance(E[:, d]) for d in range(E.shape[1])])
        self.bank = None
        return self

    def _start(self, label: int, n_joints: int) -> None:
        if self.W0 is None:
            raise ValueError("var_w is not set: pass var_w= or call fit(train) first")
        D, L = 3 * n_joints, self.n_leads
        if self.bank is None or self.reset == "trial":
            self.bank = RLSPAABank(
                D, self.n_past + 1, L, theta=self.theta0, F0=self.F0, var_w=self.W0,
                **self.options,
            )  # fmt: skip
        self._pending: dict[int, tuple[FloatArray, FloatArray, np.ndarray]] = {}

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        N, H = self.n_past, self.horizon
        bank = self.bank
        if bank is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        if N - 1 <= k < P.shape[0] - H:  # a frame with a forecast (and so an adaptation)
            self._pending[k] = self._features(k, P)
        j = k - H
        if j in self._pending:
            phi, last, _ = self._pending.pop(j)
            leads = np.asarray(self.leads)
            z = P[j + leads].reshape(len(leads), -1).T - last[:, None]  # (D, L)
            ok = seen[max(j - N + 1, 0) : j + 1].all(axis=0) & seen[j + leads].all(axis=0)
            mask = np.repeat(ok, 3)
            bank.step(np.where(mask[:, None], z, 0.0), phi, mask)

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        bank = self.bank
        if bank is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        phi, last, ok = self._pending[k]
        mean, cov = bank.predict_measurement(phi)  # (D, L), (D, L, L)
        var = np.diagonal(cov, axis1=1, axis2=2) * self.scales[None, :]  # (D, L)
        J, L = var.shape[0] // 3, self.n_leads
        v = var.reshape(J, 3, L).transpose(0, 2, 1)  # (J, L, 3)
        covs = v[..., None] * np.eye(3)
        return self._layout(mean + last[:, None], ok), covs
