r"""MEKF: an extended Kalman filter with forgetting that adapts several layers of a network.

The modified extended Kalman filter of Abuduweili and Liu ("Robust Online Model
Adaptation by Extended Kalman Filter with Exponential Moving Average and Dynamic
Multi-Epoch Strategy", L4DC 2020; their public code is ``MEKF_MA`` in
intelligent-control-lab/MEKF_MAME) generalises RLS-PAA from the last layer to any set of
layers: the state :math:`x` is the parameters of the adapted layers of an MLP
:math:`y = f(h; x)` (the earlier layers stay frozen), and each measurement z of the
output is an EKF update linearised at the current parameters, :math:`H = \partial f /
\partial x` (by back-propagation, :func:`jacobian`):

.. math::

    S = H P H^T + R, \qquad K = P H^T S^{-1}, \qquad
    v = \eta\,K (z - f(h; x)),\qquad x \leftarrow x + \bar v,

    P \leftarrow \frac{1}{\lambda}\big(P - K H P + Q\big),

with the exponential moving averages of the step, :math:`\bar v = \mu_v \bar v + (1 -
\mu_v) v`, and of P (:math:`\mu_p`, every :math:`k_p` updates), as in the public code;
:math:`\mu_v = \mu_p = 0` is plain MEKF. The dynamic multi-epoch update repeats the
update on hard samples: with thresholds :math:`(t_0, t_1)` and the cost
:math:`c = \overline{(z - f)^2}`, one update when :math:`c < t_0`, two when
:math:`t_0 \le c < t_1`, none (an outlier) otherwise; the second pass reuses the error
and the Jacobian of the first, as the public code's closure does for the last layer.

P is block diagonal. ``blocks="tensor"`` is the public code's layout (one block per
weight matrix and one per bias vector); ``"neuron"`` the node-decoupled EKF (Puskorius
and Feldkamp, 1991: one block per unit, its incoming weights and bias), whose blocks are
small enough to adapt the hidden layers in real time; ``"joint"`` one block for all.
Every layout uses the innovation covariance of all blocks, :math:`S = R + \sum_b H_b
P_b H_b^T` (the public code computes it block by block).

Stabilised forgetting (``anti_windup="regularized"``, the default, as in
:class:`~nnrls.filters.RLSPAAFilter`) replaces the division by :math:`\lambda` by
:math:`P \leftarrow (\lambda M^{-1} + (1 - \lambda) P_0^{-1})^{-1}`, :math:`M = P - KHP
+ Q`, which keeps :math:`P \le P_0` (without Q) in directions the data never excite
(dead ReLU units); ``anti_windup=None`` is the public code's.

The forecast covariance is the linearised :math:`H P H^T + R`.

The link to RLS-PAA: on the last layer only, with one joint block
(``adapt=1, blocks="joint"``), R = r I, no EMA, no multi-epoch, no anti-windup on
either side, MEKF is RLS with forgetting. With the parameters ordered output by output
(row o of the RLS :math:`\theta` is :math:`[W_{:,o}^T, b_o]`), :math:`H = I \otimes
\phi^T` and :math:`P = r\,(I \otimes F)` at every step, :math:`\lambda = \lambda_1`,
:math:`\lambda_2 = 1`; MEKF divides by :math:`\lambda` after its update and RLS-PAA
before, so MEKF started from :math:`P_0 = r (I \otimes F_0)` equals RLS-PAA started from
:math:`\lambda_1 F_0` (``tests/filters/test_mekf.py``: 1e-10).

Examples
--------
>>> g = np.random.default_rng(0)
>>> layers = [(g.normal(size=(4, 8)), np.zeros(8)), (g.normal(size=(8, 3)), np.zeros(3))]
>>> f = MEKFFilter(layers, adapt=2, P0=0.1, R=0.01)
>>> for _ in range(50):
...     h = g.normal(size=4)
...     f.step(np.tanh(h[:3]), h)
>>> f.x.shape, f.k
((67,), 50)
>>> mean, cov = f.predict_measurement(np.ones(4))
>>> mean.shape, cov.shape
((3,), (3, 3))
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import (
    MAX_MAGNITUDE,
    FloatArray,
    as_covariance,
    as_finite_array,
    as_finite_vector,
    check_int,
    check_magnitude,
    check_range,
    reject_non_real,
)
from .errors import FilterDivergenceError, FilterResetWarning
from .mekf_step import (
    Blocks,
    MEKFConstants,
    MEKFState,
    _dense,
    _groups,
    _innovation_cov,
    jacobian,
    mekf_step,
)

__all__ = ["MEKFBatchResult", "MEKFConstants", "MEKFFilter", "MEKFState", "jacobian", "mekf_step"]


@dataclass(frozen=True)
class MEKFBatchResult:
    """:meth:`MEKFFilter.batch_filter`: per step the parameters after it (T, D), the
    prior forecast (T, m), the innovation (T, m) and the update passes (T,)."""

    xs: FloatArray
    forecasts: FloatArray
    innovations: FloatArray
    passes: np.ndarray


class MEKFFilter:
    """MEKF on the last `adapt` layers of an MLP (see the module).

    Parameters
    ----------
    layers : sequence of (W, b)
        The network, W of shape (fan_in, fan_out) and b (fan_out,), the last linear.
    activation : {"relu", "sigmoid", "tanh"}
    adapt : int or "all"
        How many of the last layers are adapted (the others are frozen).
    blocks : {"neuron", "tensor", "joint"}
        The block structure of P.
    P0 : float
        Initial P = P0 I (every block).
    lam : float
        Forgetting factor, in (0, 1].
    R : float or array_like (m, m)
        Measurement noise.
    Q : float
        Process noise (Q I added in every update).
    lr, mu_v, mu_p, k_p, multi_epoch
        The step size, the EMA of the step and of P (every `k_p` updates) and the
        multi-epoch thresholds (t0, t1) or None.
    anti_windup : {"regularized", None}
    on_divergence : {"raise", "reset"}
    output_scale : array_like (m,), optional
        The output is the last layer's times this.
    output_matrix : array_like (m, m), optional
        The output is this matrix times the last layer's (replaces `output_scale`). With
        the Cholesky factor of R and the last layer mapped by its inverse, the last
        layer's units are the whitened outputs, and ``blocks="neuron"`` is then exact on
        the last layer (:class:`~nnrls.predictors.MEKFPredictor` does so).

    Attributes
    ----------
    x : numpy.ndarray, shape (D,)
        The adapted parameters (layer by layer; within a layer, unit by unit: the unit's
        incoming weights, then its bias).
    P_blocks : tuple of numpy.ndarray
        The blocks of P, stacked by size (B, d, d).
    P : numpy.ndarray, shape (D, D)
        P as a dense matrix (large for many layers).
    y, S : numpy.ndarray or None
        The last update's innovation (m,) and its covariance (m, m).
    x_prior, x_post : numpy.ndarray
        The parameters before and after the last step.
    k : int
        Update passes made.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        """The filter's own attributes keep their kinds (``f.state = None`` is refused)."""
        kinds: dict[str, Any] = {"state": MEKFState, "consts": MEKFConstants, "n_outputs": int}
        if name in kinds and not isinstance(value, kinds[name]):
            raise TypeError(f"{name} must be a {kinds[name].__name__}, got {value!r}")
        if name == "on_divergence" and value not in ("raise", "reset"):
            raise ValueError(f"on_divergence must be 'raise' or 'reset', got {value!r}")
        if name == "n_outputs" and value < 1:
            raise ValueError(f"n_outputs must be at least 1, got {value}")
        object.__setattr__(self, name, value)

    def __init__(
        self,
        layers: Sequence[tuple[Any, Any]],
        activation: str = "relu",
        *,
        adapt: int | str = 2,
        blocks: Blocks = "neuron",
        P0: float = 1e-2,
        lam: float = 0.998,
        R: Any = 1.0,
        Q: float = 0.0,
        lr: float = 1.0,
        mu_v: float = 0.0,
        mu_p: float = 0.0,
        k_p: int = 1,
        multi_epoch: tuple[float, float] | None = None,
        anti_windup: str | None = "regularized",
        on_divergence: str = "raise",
        output_scale: Any = None,
        output_matrix: Any = None,
    ) -> None:
        mats: list[FloatArray] = []
        seq: Any = layers
        if isinstance(seq, str | bytes) or not isinstance(seq, Sequence):
            raise TypeError("layers must be a sequence of (W, b) pairs")
        for i, pair in enumerate(seq):
            if not isinstance(pair, tuple | list) or len(pair) != 2:
                raise TypeError(f"layers[{i}] must be a (W, b) pair")
            W, b = pair
            reject_non_real(f"layers[{i}]", W)
            reject_non_real(f"layers[{i}]", b)
            try:
                W = np.asarray(W, dtype=float)
                b = np.asarray(b, dtype=float).ravel()
            except (TypeError, ValueError) as exc:
                raise TypeError(f"layers[{i}] must hold arrays of numbers") from exc
            finite = np.isfinite(W).all() and np.isfinite(b).all()
            if W.ndim != 2 or b.shape != (W.shape[1],) or not finite:
                raise ValueError(f"layers[{i}] must be a finite (W (in, out), b (out,)) pair")
            check_magnitude(f"layers[{i}]", W)
            check_magnitude(f"layers[{i}]", b)
            if mats and mats[-1].shape[0] != W.shape[0]:
                raise ValueError(f"layers[{i}]: W {W.shape} does not follow the layer before")
            mats.append(np.column_stack([W.T, b]))
        if not mats:
            raise ValueError("layers must hold at least one (W, b) pair")
        n = len(mats) if adapt == "all" else adapt
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= len(mats):
            raise ValueError(f"adapt must be 'all' or an int in 1..{len(mats)}, got {adapt!r}")
        if blocks not in ("tensor", "neuron", "joint"):
            raise ValueError(f"blocks must be 'tensor', 'neuron' or 'joint', got {blocks!r}")
        if activation not in ("relu", "sigmoid", "tanh"):
            raise ValueError(f"activation must be 'relu', 'sigmoid' or 'tanh', got {activation!r}")
        if anti_windup not in ("regularized", None):
            raise ValueError(f"anti_windup must be 'regularized' or None, got {anti_windup!r}")
        if on_divergence not in ("raise", "reset"):
            raise ValueError(f"on_divergence must be 'raise' or 'reset', got {on_divergence!r}")
        m = mats[-1].shape[0]
        if multi_epoch is not None:
            reject_non_real("multi_epoch", multi_epoch)
            try:
                two = np.asarray(multi_epoch, dtype=float).ravel()
            except (TypeError, ValueError):
                two = np.full(1, np.nan)  # refused just below
            if two.shape != (2,) or not np.isfinite(two).all():
                raise ValueError(f"multi_epoch must be None or (t0, t1), got {multi_epoch!r}")
            t0, t1 = float(two[0]), float(two[1])
            if not 0.0 <= t0 <= t1:
                raise ValueError(
                    f"multi_epoch must be (t0, t1) with 0 <= t0 <= t1, got {multi_epoch}"
                )
            multi_epoch = (t0, t1)
        if output_matrix is not None:
            scale = as_finite_array("output_matrix", output_matrix, (m, m))
            check_magnitude("output_matrix", scale)
        elif output_scale is not None:
            scale = np.diag(as_finite_array("output_scale", output_scale, (m,)))
            check_magnitude("output_scale", scale)
        else:
            scale = np.eye(m)
        if np.linalg.cond(scale) > 1e12:  # the outputs are unscaled through its inverse
            raise ValueError("output_matrix/output_scale must be invertible (no zero scale)")
        R_matrix = as_covariance("R", R, m, definite=True)
        check_magnitude("R", R_matrix)
        shapes = tuple((A.shape[0], A.shape[1]) for A in mats[-n:])
        self.consts = MEKFConstants(
            tuple(mats[:-n]), shapes, activation, scale, _groups(shapes, blocks),
            check_range("P0", P0, 0.0, MAX_MAGNITUDE, low_open=True),
            check_range("lam", lam, 0.0, 1.0, low_open=True),
            R_matrix,
            check_range("Q", Q, 0.0, MAX_MAGNITUDE),
            check_range("lr", lr, 0.0, MAX_MAGNITUDE, low_open=True),
            check_range("mu_v", mu_v, 0.0, 1.0, high_open=True),
            check_range("mu_p", mu_p, 0.0, 1.0, high_open=True),
            check_int("k_p", k_p), multi_epoch, anti_windup == "regularized",
        )  # fmt: skip
        self.blocks = blocks
        self.on_divergence = on_divergence
        self.n_inputs = mats[0].shape[1] - 1
        self.n_outputs = m
        self.x0 = np.concatenate([A.ravel() for A in mats[-n:]])
        self.state = self._initial()
        self.y: FloatArray | None = None
        self.S: FloatArray | None = None
        self.x_prior = self.x_post = self.x0.copy()
        self.n_resets = 0

    def _initial(self) -> MEKFState:
        c = self.consts
        P = tuple(
            np.broadcast_to(c.p0 * np.eye(g.shape[1]), (g.shape[0], g.shape[1], g.shape[1])).copy()
            for g in c.groups
        )
        return MEKFState(self.x0.copy(), P, np.zeros_like(self.x0), P)

    # ------------------------------------------------------------------ views
    @property
    def x(self) -> FloatArray:
        return self.state.x

    @property
    def k(self) -> int:
        return self.state.k

    @property
    def P_blocks(self) -> tuple[FloatArray, ...]:
        return self.state.P

    @property
    def P(self) -> FloatArray:
        return _dense(self.consts, self.state.P)

    @property
    def R(self) -> FloatArray:
        return self.consts.R

    @property
    def log_likelihood(self) -> float:
        """Log-density of the last innovation under N(0, S) (computed when read)."""
        if self.y is None or self.S is None or not np.isfinite(self.y).all():
            return float("nan")
        from ..gaussian import log_pdf

        return float(log_pdf(self.y, self.S))

    # ------------------------------------------------------------------ filter API
    def _h(self, h: Any) -> FloatArray:
        """The input h, checked: shape (n_inputs,), finite, of magnitude at most
        :data:`~nnrls._validation.MAX_MAGNITUDE`."""
        return as_finite_vector("h", h, self.n_inputs, copy=False)

    def _z(self, z: Any) -> FloatArray | None:
        """The measurement z (None: none), checked as :meth:`_h`."""
        return None if z is None else as_finite_vector("z", z, self.n_outputs, copy=False)

    def predict(self) -> None:
        """The time update: the parameters are constant (Q enters with the update), so
        this only keeps the prior snapshot (``x_prior``)."""
        self.x_prior = self.state.x

    def update(self, z: Any, h: Any) -> None:
        """Adapt to the measurement z (m,) of the output at the input h; z None: none.

        z and h are checked first (shape, finite, magnitude at most
        :data:`~nnrls._validation.MAX_MAGNITUDE`): a bad one raises ValueError or
        TypeError naming it, and the filter is unchanged."""
        H = self._h(h)
        Z = self._z(z)
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                new, y, S, _ = mekf_step(self.consts, self.state, Z, H)
            healthy = np.isfinite(new.x).all() and all(np.isfinite(P).all() for P in new.P)
            if healthy:  # the next forecast at the same input must not overflow
                ahead = jacobian(self.consts, new.x, H)[0]
                healthy = bool(np.isfinite(ahead * ahead).all())
        except np.linalg.LinAlgError:
            healthy, new, y, S = False, self.state, np.zeros(0), np.zeros(0)
        if not healthy:
            if self.on_divergence == "raise":
                raise FilterDivergenceError(
                    "MEKF: the update failed its health check (S not positive definite, or "
                    "parameters or P not finite); the filter is left at its last good step"
                )
            warnings.warn("MEKF diverged and was reset", FilterResetWarning, stacklevel=2)
            new = self._initial()
            self.n_resets += 1
        self.state = new
        self.y, self.S = (y, S) if healthy else (None, None)
        self.x_post = new.x

    def step(self, z: Any, h: Any) -> None:
        """:meth:`predict`, then :meth:`update` (the inputs checked first, so that a bad
        one changes nothing)."""
        H = self._h(h)
        Z = self._z(z)
        prior = self.x_prior
        self.predict()
        try:
            self.update(Z, H)
        except FilterDivergenceError:
            self.x_prior = prior  # a refused step changes nothing
            raise

    def predict_measurement(self, h: Any) -> tuple[FloatArray, FloatArray]:
        """The forecast f(h; x) (m,) and its linearised covariance H P H^T + R."""
        with np.errstate(over="ignore", invalid="ignore"):
            y, H = jacobian(self.consts, self.state.x, self._h(h))
            S = _innovation_cov(self.consts, self.state.P, H)
        if not (np.isfinite(y).all() and np.isfinite(S).all()):
            raise ValueError("h is too large: the forecast or its covariance overflows")
        return y, S

    def batch_filter(self, zs: Any, hs: Any) -> MEKFBatchResult:
        """Step through measurements zs (T, m) at inputs hs (T, n_in) (NaN rows of zs:
        missing); the state ends as after T steps."""
        T = np.shape(hs)[0] if np.ndim(hs) == 2 else -1
        Hs = as_finite_array("hs", hs, (T, self.n_inputs))
        check_magnitude("hs", Hs)
        reject_non_real("zs", zs)
        try:
            Z = np.array(zs, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"zs must be a numeric array of shape ({T}, {self.n_outputs}), "
                f"got {type(zs).__name__}"
            ) from exc
        if Z.shape != (T, self.n_outputs):
            raise ValueError(f"zs must have shape ({T}, {self.n_outputs}), got {Z.shape}")
        if np.isinf(Z).any():
            raise ValueError("zs must not be infinite (a missing measurement is a NaN row)")
        check_magnitude("zs", Z, allow_nan=True)
        # every attribute a step sets is replaced, never changed in place: a shallow copy
        # restores the filter exactly (state, y, S, x_prior, x_post, n_resets)
        saved = dict(self.__dict__)
        xs = np.empty((T, self.x0.size))
        fc = np.empty((T, self.n_outputs))
        inn = np.full((T, self.n_outputs), np.nan)
        passes = np.zeros(T, dtype=int)
        try:
            for t in range(T):
                fc[t] = jacobian(self.consts, self.state.x, Hs[t])[0]
                k0 = self.state.k
                self.step(Z[t] if np.isfinite(Z[t]).all() else None, Hs[t])
                if self.y is not None:
                    inn[t] = self.y
                passes[t] = self.state.k - k0
                xs[t] = self.state.x
        except BaseException:
            self.__dict__.clear()
            self.__dict__.update(saved)
            raise
        return MEKFBatchResult(xs, fc, inn, passes)

    def reset(self) -> None:
        """Back to the initial parameters and P."""
        self.state = self._initial()
        self.y = self.S = None

    def __repr__(self) -> str:
        return (
            f"MEKFFilter(D={self.x0.size}, blocks={self.blocks!r}, lam={self.consts.lam}, "
            f"k={self.k})"
        )
