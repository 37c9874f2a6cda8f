r"""Kalman-filter baselines: constant velocity and constant acceleration in 3-D.

The motion models are those of :mod:`nnrls.predictors.kinematics`; the filter is
:class:`filterpy.kalman.KalmanFilter`, and the forecast of the next M positions is the
joint Gaussian of :func:`~nnrls.predictors.kinematics.gaussian_forecast`. q and r are
fitted on training trials by maximising the innovation log-likelihood
(:meth:`KalmanPredictor.fit`, scipy.optimize over log q and log r).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import minimize

from .._validation import MAX_MAGNITUDE, FloatArray, check_choice, check_range
from ..data.windows import Leads
from ..gaussian import log_pdf
from .base import Predictor
from .kinematics import gaussian_forecast, initial_state, kinematic_model

__all__ = ["KalmanPredictor", "innovation_loglik", "innovation_loglik_batch"]


def innovation_loglik(
    positions: FloatArray, order: int, q: float, r: float, spread: float
) -> float:
    """Sum of the innovation log-likelihoods of one trajectory (the first sample initialises)."""
    F, Q, H, R = kinematic_model(order, q, r)
    seen = np.flatnonzero(np.isfinite(positions).all(axis=1))
    if seen.size == 0:
        return 0.0
    positions = positions[seen[0] :]
    x, P = initial_state(order, positions[0], r, spread)
    total = 0.0
    for z in positions[1:]:
        x = F @ x
        P = F @ P @ F.T + Q
        if not np.isfinite(z).all():
            continue  # a missing frame: prediction only
        y = z - H @ x
        S = H @ P @ H.T + R
        total += log_pdf(y, S)
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ y
        IKH = np.eye(len(x)) - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
    return float(total)


def _axis_gains(
    order: int, q: float, r: float, spread: float, T: int
) -> tuple[FloatArray, FloatArray]:
    """Innovation variances S_t and gains K_t (t = 1..T-1) of one axis of the model.

    The 3-D model is three identical, independent axes (block-diagonal F, Q, H, R and
    initial P), and the covariance recursion does not depend on the data: one scalar
    recursion serves every axis of every trial that has no missing frame.
    """
    d = order + 1
    F, Q, _, _ = kinematic_model(order, q, r)
    F1, Q1 = F[:d, :d], Q[:d, :d]
    P = np.eye(d) * spread
    P[0, 0] = r
    S = np.empty(T)
    K = np.empty((T, d))
    eye = np.eye(d)
    for t in range(1, T):
        P = F1 @ P @ F1.T + Q1
        s = P[0, 0] + r
        k = P[:, 0] / s
        A = eye.copy()
        A[:, 0] -= k
        P = A @ P @ A.T + r * np.outer(k, k)
        S[t], K[t] = s, k
    return S, K


def innovation_loglik_batch(
    trials: list[FloatArray], order: int, q: float, r: float, spread: float
) -> float:
    """:func:`innovation_loglik` summed over trials, vectorised over trials and axes.

    Trials with a missing frame after their first observation take the one-by-one loop.
    """
    whole = [p for p in trials if np.isfinite(p).all()]
    total = sum(
        innovation_loglik(p, order, q, r, spread) for p in trials if not np.isfinite(p).all()
    )
    if not whole:
        return float(total)
    d = order + 1
    T = max(len(p) for p in whole)
    S, K = _axis_gains(order, q, r, spread, T)
    F1 = kinematic_model(order, q, r).F[:d, :d]
    B = len(whole)
    Z = np.full((T, 3 * B), np.nan)
    for i, p in enumerate(whole):
        Z[: len(p), 3 * i : 3 * i + 3] = p
    X = np.zeros((d, 3 * B))
    X[0] = Z[0]
    half_log = 0.5 * np.log(2.0 * np.pi)
    for t in range(1, T):
        X = F1 @ X
        y = Z[t] - X[0]
        live = np.isfinite(y)
        yl = y[live]
        total += float(-0.5 * np.sum(yl * yl) / S[t] - yl.size * (0.5 * np.log(S[t]) + half_log))
        X[:, live] += K[t][:, None] * yl[None, :]
    return float(total)


class KalmanPredictor(Predictor):
    """Constant-velocity (``model="cv"``) or constant-acceleration (``"ca"``) Kalman filter.

    Examples
    --------
    >>> kf = KalmanPredictor("cv", q=1e-6, r=1e-6)
    >>> line = np.arange(10)[:, None] * np.array([[0.01, 0.02, 0.0]])
    >>> res = kf.run_trial(line, label=1)
    >>> bool(np.allclose(res.means[-1], res.targets[-1], atol=1e-4))
    True
    """

    adaptive = False
    imputes = False
    _choices: ClassVar[dict[str, tuple[str, ...]]] = {"model": ("cv", "ca")}

    def __init__(
        self,
        model: Literal["cv", "ca"] = "cv",
        *,
        n_past: int = 3,
        horizon: Leads = 3,
        q: float = 1e-5,
        r: float = 1e-6,
        spread: float = 1.0,
    ) -> None:
        super().__init__(n_past, horizon)
        self.model = check_choice("model", model, self._choices["model"])
        self.name = f"kalman-{model}"
        self.q = check_range("q", q, 0.0, MAX_MAGNITUDE, low_open=True)
        self.r = check_range("r", r, 0.0, MAX_MAGNITUDE, low_open=True)
        self.spread = check_range("spread", spread, 0.0, np.inf, low_open=True, high_open=True)
        self.kf: KalmanFilter | None = None

    def fit(self, train: Any, max_frames: int = 3000) -> KalmanPredictor:
        """Maximise the innovation log-likelihood over (log q, log r) on training trials.

        At most `max_frames` frames of the training trials are used (whole trials, in
        order), to bound the cost.
        """
        trials, used = [], 0
        for tr in train:
            P = np.asarray(tr.positions)
            if np.isfinite(P).all(axis=1).sum() < 3:  # no innovation to score q and r on
                continue
            trials.append(P)
            used += len(tr)
            if used >= max_frames:
                break
        if not trials:
            raise ValueError(
                "fit needs at least one training trajectory with 3 or more valid frames "
                "(frames that are not NaN)"
            )

        def nll(params: FloatArray) -> float:
            q, r = np.exp(params)
            return -innovation_loglik_batch(trials, self.order, q, r, self.spread)

        start = np.log([self.q, self.r])
        res = minimize(nll, start, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3})
        self.q, self.r = (float(v) for v in np.exp(res.x))
        return self

    @property
    def order(self) -> int:
        """The motion model's order: 1 constant velocity, 2 constant acceleration."""
        return 1 if self.model == "cv" else 2

    @property
    def ready(self) -> bool:
        return super().ready and self.kf is not None

    def _start(self) -> None:
        self.kf = None

    def _observed(self) -> None:
        z = self._hist[-1]
        seen = self._seen[-1]
        if self.kf is None:
            if not seen:
                return
            F, Q, H, R = kinematic_model(self.order, self.q, self.r)
            kf = KalmanFilter(dim_x=F.shape[0], dim_z=3)
            kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
            x, P = initial_state(self.order, z, self.r, self.spread)
            kf.x, kf.P = x, P
            self.kf = kf
            return
        self.kf.predict()
        if seen:  # a missing frame is a prediction without an update
            self.kf.update(z)

    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        if self.kf is None:  # pragma: no cover - guarded by ready
            raise ValueError("no observation yet")
        kf = self.kf
        return gaussian_forecast(
            kf.F,
            kf.Q,
            kf.H,
            kf.R,
            np.asarray(kf.x, dtype=float).ravel(),
            np.asarray(kf.P, dtype=float),
            self.leads,
        )
