r"""Whole-body predictors: every joint of a body forecast together, one frame at a time.

A whole-body predictor reads a trial's positions, shape (T, J, 3), and at each frame k
forecasts every joint's next M positions with a 95 % ellipsoid per joint and horizon,
under the causal protocol (at time k it has seen frames 0..k and nothing later).

:class:`BodyConstantVelocity`
    :math:`\hat p_j(k+h) = p_j(k) + h\,(p_j(k) - p_j(k-1))`, with the residual
    covariance of the training windows (pooled over joints).
:class:`BodyKalmanCV`
    A constant-velocity Kalman filter per joint (:mod:`nnrls.predictors.kinematics`),
    the J filters stepped as stacked arrays; the axes are independent and identical, so
    one 2 x 2 covariance per joint serves its three axes. It equals
    :class:`~nnrls.predictors.KalmanPredictor` joint by joint (test).
:class:`BodyRLSPredictor`
    The semi-adaptable network for the whole body: one network shared by all joints,
    trained offline on every joint's windows (the past positions relative to the joint's
    last one and the action label as inputs, the residual of constant-velocity
    extrapolation as targets: :mod:`nnrls.parameterization`), and each joint's last
    layer adapted online by its own filter of an :class:`~nnrls.filters.RLSPAABank`,

    .. math::

        \hat x_j(k+1|k) = \theta_{j,k}\,\phi(s_{j,k}) + c(s_{j,k}), \qquad
        X_j(k+1|k) = \kappa \odot \big(\Phi_{j,k} X_{\tilde\theta\tilde\theta,j}(k)
            \Phi_{j,k}^T + W\big),

    with :math:`\kappa` the per-horizon calibration scales chosen on training trials.
    The features of all joints are one batched call of the network. A translation-
    invariant network needs no joint identity to be useful to every joint; what is
    particular to a joint is learnt online, in its own last layer.

Examples
--------
>>> from nnrls.predictors.body_kinematic import BodyConstantVelocity
>>> P = np.cumsum(np.full((30, 2, 3), 0.01), axis=0)  # two joints moving straight
>>> cv = BodyConstantVelocity(horizon=2, cov=np.eye(6) * 1e-6)
>>> res = cv.run_trial(P)
>>> res.means.shape, res.covs.shape, float(np.abs(res.errors).max()) < 1e-12
((26, 2, 6), (26, 2, 2, 3, 3), True)
"""

from __future__ import annotations

import functools
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import (
    FloatArray,
    as_covariance,
    as_parameter,
    check_int,
    check_magnitude,
    reject_non_real,
)
from ..data.body import check_body_set
from ..data.windows import MAX_FRAMES, Leads, lead_frames, smooth_positions
from ..features import FeatureMap
from ..filters import RLSPAABank
from .base import residual_covariance
from .checks import as_scales
from .guard import guarded
from .labels import MAX_LABEL

__all__ = [
    "BodyForecast",
    "BodyPredictor",
    "BodyRLSPredictor",
    "body_windows",
]


@dataclass(frozen=True)
class BodyForecast:
    """The forecasts of one whole-body trial, one row per scored frame k.

    Attributes
    ----------
    times : numpy.ndarray of int, shape (K,)
    means : numpy.ndarray, shape (K, J, 3L)
        Forecasts of every joint's positions at the L lead times (1..M for a horizon).
    covs : numpy.ndarray, shape (K, J, L, 3, 3)
        The covariance of each joint's forecast at each lead time (the 3 x 3 diagonal
        blocks of its 3L x 3L covariance).
    targets : numpy.ndarray, shape (K, J, 3L)
        The true positions (NaN where a frame is missing).
    valid : numpy.ndarray of bool, shape (K, J)
        Whether the joint's window and targets were all observed.
    step_seconds : numpy.ndarray, shape (K,)
        Wall time of one frame (all joints: adaptation and forecast).
    """

    times: np.ndarray
    means: FloatArray
    covs: FloatArray
    targets: FloatArray
    valid: np.ndarray
    step_seconds: FloatArray
    #: the lead times in frames (empty: 1..L)
    leads: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.leads:
            object.__setattr__(self, "leads", tuple(range(1, self.means.shape[-1] // 3 + 1)))

    @property
    def errors(self) -> FloatArray:
        """Targets minus forecasts (K, J, 3M)."""
        out: FloatArray = self.targets - self.means
        return out


def body_windows(
    trials: Any, n_past: int, horizon: Leads, stride: int = 1
) -> tuple[FloatArray, FloatArray]:
    """Windows ``(S, X)`` of every joint of every trial, pooled (rows: frame x joint).

    ``S = [p(k-N+1), ..., p(k), a, 1]`` and ``X = [p(k+h_1), ..., p(k+h_L)]`` for each
    joint (lead times of `horizon`: 1..M for an int; complete windows only), every
    `stride`-th frame.
    """
    N = check_int("n_past", n_past)
    check_int("stride", stride)
    check_body_set("trials", trials)
    leads = np.asarray(lead_frames(horizon))
    M, L = int(leads[-1]), leads.size
    S_parts, X_parts = [], []
    for tr in trials:
        P = np.asarray(tr.positions, dtype=float)
        T, J, _ = P.shape
        for k in range(N - 1, T - M, stride):
            past = P[k - N + 1 : k + 1].transpose(1, 0, 2).reshape(J, 3 * N)
            fut = P[k + leads].transpose(1, 0, 2).reshape(J, 3 * L)
            s = np.hstack([past, np.full((J, 1), float(tr.label)), np.ones((J, 1))])
            ok = np.isfinite(past).all(axis=1) & np.isfinite(fut).all(axis=1)
            S_parts.append(s[ok])
            X_parts.append(fut[ok])
    if not sum(len(s) for s in S_parts):
        raise ValueError(f"no complete windows of n_past={N} and horizon={M} in the trials")
    return np.concatenate(S_parts), np.concatenate(X_parts)


def smooth_body(positions: FloatArray) -> FloatArray:
    """The paper's smoothing (:func:`~nnrls.data.windows.smooth_positions`) of every joint."""
    return smooth_positions(positions)


class BodyPredictor(ABC):
    """A whole-body predictor (see the module): :meth:`fit`, then :meth:`run_trial`."""

    name = "body"
    min_history = 2
    #: forecasts from stand-ins across a gap, with the covariance widened (the Kalman
    #: filter predicts through gaps itself)
    imputes = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """:meth:`run_trial` and :meth:`fit` of every subclass run under the guard of
        :mod:`nnrls.predictors.guard`: a call that raises changes nothing."""
        super().__init_subclass__(**kwargs)
        fit = cls.__dict__.get("fit")
        if callable(fit) and not getattr(fit, "__guarded__", False):
            cls.fit = _checks_body_train(fit)  # type: ignore[method-assign]
        for name in ("run_trial", "fit"):
            method = cls.__dict__.get(name)
            if callable(method) and not getattr(method, "__guarded__", False):
                setattr(cls, name, guarded(full=True)(method))

    def __init__(self, *, n_past: int = 3, horizon: Leads = 3) -> None:
        self.n_past = check_int("n_past", n_past, maximum=MAX_FRAMES)
        #: the lead times in frames (1..M for a horizon M)
        self.leads: tuple[int, ...] = lead_frames(horizon)
        #: the farthest lead time
        self.horizon: int = self.leads[-1]

    @property
    def n_leads(self) -> int:
        """Number of lead times L."""
        return len(self.leads)

    @guarded(full=True)
    def fit(self, train: Any) -> BodyPredictor:
        """Fit on training trials (:class:`~nnrls.data.body.BodySet`); default: nothing."""
        return self

    @abstractmethod
    def _start(self, label: int, n_joints: int) -> None: ...

    @abstractmethod
    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None: ...

    @abstractmethod
    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Means (J, 3L) and per-lead covariances (J, L, 3, 3) at frame k."""

    @guarded(full=True)
    def run_trial(self, positions: Any, label: int = 0) -> BodyForecast:
        """Every frame of a trial in order (causal protocol); positions (T, J, 3).

        A forecast is made at every frame k with N past frames and a frame at the farthest
        lead time (k < T - h_L); every frame is observed, the last h_L too, so that the
        forecasts of the last rows are scored and adapted on (what the predictor learns
        from them carries over to the next trial where its state is kept), as
        :meth:`Predictor.run_trial <nnrls.predictors.Predictor.run_trial>` does. A call
        that raises (a bad argument, a filter that diverges) leaves the predictor exactly
        as it was."""
        reject_non_real("positions", positions)
        try:
            P = np.asarray(positions, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TypeError("positions must be an array of numbers of shape (T, J, 3)") from exc
        if P.ndim != 3 or P.shape[2] != 3 or P.shape[1] == 0 or P.shape[0] == 0:
            raise ValueError(f"positions must have shape (T, J, 3), T, J >= 1, got {P.shape}")
        if np.isinf(P).any():
            raise ValueError("positions must not be infinite (a missing frame is NaN)")
        check_magnitude("positions", P, allow_nan=True)
        if isinstance(label, bool) or not isinstance(label, int | np.integer):
            raise TypeError(f"label must be an integer, got {label!r}")
        if abs(int(label)) > MAX_LABEL:  # the networks take it as an input
            raise ValueError(f"label must be an integer within +-{MAX_LABEL}, got {label}")
        T, J, _ = P.shape
        N, M, L = self.n_past, self.horizon, self.n_leads
        leads = np.asarray(self.leads)
        first = max(N, self.min_history) - 1
        seen = np.isfinite(P).all(axis=2)
        self._start(int(label), J)
        rows = range(first, T - M)
        K = len(rows)
        means = np.full((K, J, 3 * L), np.nan)
        covs = np.full((K, J, L, 3, 3), np.nan)
        targets = np.full((K, J, 3 * L), np.nan)
        valid = np.zeros((K, J), dtype=bool)
        steps = np.zeros(K)
        filled = P.copy()  # missing frames replaced by stand-ins, causally
        last = np.full(J, -(10**9))  # the newest observed frame of each joint
        widen = leads[None, :].astype(float)
        for k in range(T):
            t0 = time.perf_counter()
            _stand_in(filled, seen, k)
            last[seen[k]] = k
            self._observe(k, filled, seen)
            if k < first or k >= T - M:  # no forecast: too early, or no target to score
                continue
            i = k - first
            means[i], covs[i] = self._forecast(k, filled)
            if self.imputes:  # across a gap, widen as the one-joint predictors do
                gap = k - last
                gap[(gap == 0) & ~seen[max(k - N + 1, 0) : k + 1].all(axis=0)] = 1
                if (gap > 0).any():
                    g = np.minimum(gap, T)[:, None].astype(float)
                    d = (g + widen) / widen  # (J, L)
                    covs[i] = covs[i] * (d * d)[:, :, None, None]
            steps[i] = time.perf_counter() - t0
            targets[i] = P[k + leads].transpose(1, 0, 2).reshape(J, 3 * L)
            lo = k - max(N, self.min_history) + 1
            valid[i] = seen[lo : k + 1].all(axis=0) & seen[k + leads].all(axis=0)
        return BodyForecast(
            np.arange(first, first + K), means, covs, targets, valid, steps, self.leads
        )


def _scalar_gain(F0: Any) -> float:
    """One initial gain for every filter of a whole-body bank (F0 times the identity)."""
    value = as_parameter("F0", F0)
    if np.ndim(value) != 0:
        raise TypeError(
            f"F0 must be a real number (one gain for every filter), got {np.shape(value)}"
        )
    return float(value)


def _checks_body_train(fit: Any) -> Any:
    """`fit` that first checks its training set (a non-empty set of whole-body trials)."""

    @functools.wraps(fit)
    def checked(self: Any, train: Any, *args: Any, **kwargs: Any) -> Any:
        check_body_set("train", train)
        return fit(self, train, *args, **kwargs)

    return checked


def _stand_in(filled: FloatArray, seen: np.ndarray, k: int) -> None:
    """Replace the unobserved joints of frame k by constant-velocity extrapolation of the
    (filled) frames k-1 and k-2, as :meth:`Predictor._stand_in` does for one joint."""
    miss = ~seen[k]
    if not miss.any() or k == 0:
        return
    prev = filled[k - 1, miss]
    if k >= 2:
        two = 2.0 * prev - filled[k - 2, miss]
        prev = np.where(np.isfinite(two), two, prev)
    filled[k, miss] = prev


def _extrapolate(P: FloatArray, k: int, leads: tuple[int, ...]) -> FloatArray:
    v = P[k] - P[k - 1]
    h = np.asarray(leads, dtype=float)[None, :, None]
    out: FloatArray = (P[k][:, None, :] + h * v[:, None, :]).reshape(P.shape[1], 3 * len(leads))
    return out


def _blocks(C: FloatArray, M: int) -> FloatArray:
    """The M diagonal 3 x 3 blocks of a 3M x 3M covariance (or a stack of them)."""
    idx = np.arange(M)
    out: FloatArray = C.reshape(*C.shape[:-2], M, 3, M, 3)[..., idx, :, idx, :]
    if out.ndim > 3:  # fancy indexing moves the horizon axis first
        out = np.moveaxis(out, 0, -3)
    return out


class BodyRLSPredictor(BodyPredictor):
    """The whole-body semi-adaptable network (see the module).

    Parameters
    ----------
    feature_map : FeatureMap
        The shared network (any parameterization: its ``offset`` is added back).
    F0 : float
        Initial gain of every joint's filter (a scalar times the identity).
    var_w : array_like (3M, 3M), optional
        Measurement noise; :meth:`fit` sets it from the network's training residuals.
    scales : array_like (M,), optional
        Per-horizon covariance calibration (ones by default).
    reset : {"trial", "keep"}
        Restart every filter at each trial, or keep adapting across trials.
    **options
        Other fields of :class:`~nnrls.filters.RLSPAAConfig` (``lam1``, ...).
    """

    name = "rls-paa-cv"

    def __init__(
        self,
        feature_map: FeatureMap,
        *,
        F0: float = 1.0,
        var_w: Any = None,
        scales: Any = None,
        reset: str = "trial",
        **options: Any,
    ) -> None:
        if not isinstance(feature_map, FeatureMap):
            raise TypeError(
                f"feature_map must be a FeatureMap (the shared network), got "
                f"{type(feature_map).__name__}"
            )
        super().__init__(n_past=feature_map.n_past, horizon=feature_map.leads)
        if reset not in ("trial", "keep"):
            raise ValueError(f"reset must be 'trial' or 'keep', got {reset!r}")
        from ..filters import RLSPAAConfig

        self.feature_map = feature_map
        self.F0 = _scalar_gain(F0)
        self.reset, self.options = reset, dict(options)
        RLSPAAConfig.build(None, **self.options)  # the bank's options, checked now
        m = 3 * self.n_leads
        self.W0 = None if var_w is None else as_covariance("var_w", var_w, m)
        L = self.n_leads
        self.scales = np.ones(L) if scales is None else as_scales("scales", scales, L)
        self.bank: RLSPAABank | None = None

    def fit(self, train: Any) -> BodyRLSPredictor:
        """W: the offline network's residual covariance on the training windows."""
        S, X = body_windows(train, self.n_past, self.leads, stride=2)
        fm = self.feature_map
        self.W0 = residual_covariance(X - fm.forward(S))
        self.bank = None
        return self

    def _start(self, label: int, n_joints: int) -> None:
        if self.W0 is None:
            raise ValueError("var_w is not set: pass var_w= or call fit(train) first")
        fm = self.feature_map
        if self.bank is None or self.reset == "trial" or self.bank.shape[0] != n_joints:
            self.bank = RLSPAABank(
                n_joints, fm.n_features, 3 * self.n_leads, theta=fm.initial_theta(),
                F0=self.F0, var_w=self.W0, **self.options,
            )  # fmt: skip
        self._label = float(label)
        self._pending: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._scale = np.repeat(np.sqrt(self.scales), 3)

    def _window(self, k: int, P: FloatArray) -> FloatArray:
        N = self.n_past
        J = P.shape[1]
        past = P[k - N + 1 : k + 1].transpose(1, 0, 2).reshape(J, 3 * N)
        return np.hstack([past, np.full((J, 1), self._label), np.ones((J, 1))])

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        N, M = self.n_past, self.horizon
        bank = self.bank
        if bank is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        if N - 1 <= k < P.shape[0] - M:  # a frame with a forecast (and so an adaptation)
            s = self._window(k, P)  # P holds stand-ins for missing frames
            ok = np.isfinite(s).all(axis=1)
            s[~ok] = 0.0  # a joint not yet seen: no forecast (NaN below)
            fm = self.feature_map
            self._pending[k] = (fm.phi(s), fm.offset(s))  # all joints, one batched call
        j = k - M
        if j in self._pending:
            phi, off = self._pending.pop(j)
            J = P.shape[1]
            leads = np.asarray(self.leads)
            target = P[j + leads].transpose(1, 0, 2).reshape(J, 3 * self.n_leads)
            mask: np.ndarray = np.asarray(
                seen[max(j - N + 1, 0) : j + 1].all(axis=0) & seen[j + leads].all(axis=0)
            )
            bank.step(np.where(mask[:, None], target - off, 0.0), phi, mask)

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        bank = self.bank
        if bank is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        phi, off = self._pending[k]
        mean, cov = bank.predict_measurement(phi)
        c = self._scale
        cov = cov * (c[:, None] * c[None, :])
        ok = np.isfinite(P[k - self.n_past + 1 : k + 1]).all(axis=(0, 2))
        mean = mean + off
        mean[~ok] = np.nan
        return mean, _blocks(cov, self.n_leads)


def __getattr__(name: str) -> Any:
    """The kinematic whole-body baselines live in :mod:`.body_kinematic` (kept importable
    from here)."""
    if name in ("BodyConstantVelocity", "BodyKalmanCV", "BodyZeroVelocity"):
        from . import body_kinematic

        return getattr(body_kinematic, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
