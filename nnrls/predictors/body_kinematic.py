"""Kinematic whole-body baselines: constant velocity, zero velocity (the last pose) and
a constant-velocity Kalman filter per joint, batched over joints (see
:mod:`nnrls.predictors.body`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray, as_covariance, check_int, check_range
from ..data.windows import Leads
from .base import residual_covariance
from .body import BodyPredictor, _blocks, _extrapolate, body_windows
from .kinematics import kinematic_model

__all__ = ["BodyConstantVelocity", "BodyKalmanCV", "BodyZeroVelocity"]


class BodyConstantVelocity(BodyPredictor):
    """Constant-velocity extrapolation of every joint (see the module)."""

    name = "const-velocity"

    def __init__(self, *, n_past: int = 3, horizon: Leads = 3, cov: Any = None) -> None:
        super().__init__(n_past=n_past, horizon=horizon)
        self.cov = None if cov is None else as_covariance("cov", cov, 3 * self.n_leads)

    def fit(self, train: Any) -> BodyConstantVelocity:
        """The covariance of the extrapolation residuals of the training windows."""
        S, X = body_windows(train, 2, self.leads)
        last, prev = S[:, 3:6], S[:, 0:3]
        h = np.asarray(self.leads, dtype=float)[None, :, None]
        pred = (last[:, None, :] + h * (last - prev)[:, None, :]).reshape(len(S), -1)
        self.cov = residual_covariance(X - pred)
        return self

    def _start(self, label: int, n_joints: int) -> None:
        if self.cov is None:
            raise ValueError("cov is not set: pass cov= or call fit(train) first")
        self._block = np.broadcast_to(_blocks(self.cov, self.n_leads), (n_joints,) + (
            self.n_leads, 3, 3))  # fmt: skip

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        return None

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _extrapolate(P, k, self.leads), self._block


class BodyZeroVelocity(BodyPredictor):
    """The last observed pose repeated at every lead time (the zero-velocity baseline of
    Martinez, Black and Romero, CVPR 2017), with the covariance of its training residuals.
    """

    name = "zero-velocity"
    min_history = 1

    def __init__(self, *, n_past: int = 3, horizon: Leads = 3, cov: Any = None) -> None:
        super().__init__(n_past=n_past, horizon=horizon)
        self.cov = None if cov is None else as_covariance("cov", cov, 3 * self.n_leads)

    def fit(self, train: Any) -> BodyZeroVelocity:
        """The covariance of the last pose's residuals on the training windows."""
        S, X = body_windows(train, 1, self.leads)
        self.cov = residual_covariance(X - np.tile(S[:, 0:3], self.n_leads))
        return self

    def _start(self, label: int, n_joints: int) -> None:
        if self.cov is None:
            raise ValueError("cov is not set: pass cov= or call fit(train) first")
        self._block = np.broadcast_to(
            _blocks(self.cov, self.n_leads), (n_joints, self.n_leads, 3, 3)
        )

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        return None

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.tile(P[k], self.n_leads), self._block


class BodyKalmanCV(BodyPredictor):
    """A constant-velocity Kalman filter per joint, stacked (see the module).

    Parameters
    ----------
    q, r : float
        Process and measurement noise variances (:func:`kinematic_model`); :meth:`fit`
        fits them by :meth:`KalmanPredictor.fit` on the training joints.
    spread : float
        Initial velocity variance.
    """

    name = "kalman-cv"
    min_history = 1
    imputes = False

    def __init__(
        self,
        *,
        n_past: int = 3,
        horizon: Leads = 3,
        q: float = 1e-5,
        r: float = 1e-6,
        spread: float = 1.0,
    ) -> None:
        super().__init__(n_past=n_past, horizon=horizon)
        self.q = check_range("q", q, 0.0, MAX_MAGNITUDE, low_open=True)
        self.r = check_range("r", r, 0.0, MAX_MAGNITUDE, low_open=True)
        self.spread = check_range("spread", spread, 0.0, MAX_MAGNITUDE, low_open=True)

    def fit(
        self, train: Any, max_frames: int = 6000, seed: int = 0
    ) -> BodyKalmanCV:  # pragma: no branch
        """q and r by maximum innovation likelihood on (trial, joint) pairs of `train`,
        taken in a seeded random order up to `max_frames` frames."""
        from ..data.trajectory import Trajectory, TrajectorySet
        from .kalman import KalmanPredictor

        check_int("max_frames", max_frames)
        check_int("seed", seed, minimum=0)
        pairs = [(t, j) for t in range(len(train)) for j in range(train[t].n_joints)]
        order = np.random.default_rng(seed).permutation(len(pairs))
        trs = [
            Trajectory(train[t].positions[:, j], train[t].label, f"{t}-{j}", fps=train[t].fps)
            for t, j in (pairs[i] for i in order)
        ]
        kf = KalmanPredictor("cv", q=self.q, r=self.r, spread=self.spread)
        kf.fit(TrajectorySet(trs, "joints"), max_frames=max_frames)
        self.q, self.r = kf.q, kf.r
        return self

    def _start(self, label: int, n_joints: int) -> None:
        F, Q, _, _ = kinematic_model(1, self.q, self.r)
        self._F, self._Q = F[:2, :2], Q[:2, :2]
        self._x = np.zeros((n_joints, 3, 2))  # per joint, per axis: position, velocity
        self._P = np.zeros((n_joints, 2, 2))
        self._on = np.zeros(n_joints, dtype=bool)

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        F, Q, r = self._F, self._Q, self.r
        z, obs = P[k], seen[k]
        on = self._on
        # predict every running filter: x = F x, P = F P F^T + Q
        self._x[on] = self._x[on] @ F.T
        self._P[on] = F @ self._P[on] @ F.T + Q
        upd = on & obs
        if upd.any():
            Pj = self._P[upd]
            s = Pj[:, 0, 0] + r  # innovation variance (every axis)
            g = Pj[:, :, 0] / s[:, None]  # gain (J', 2)
            y = z[upd] - self._x[upd][:, :, 0]  # innovations (J', 3)
            self._x[upd] += y[:, :, None] * g[:, None, :]  # x = x + K y
            A = np.broadcast_to(np.eye(2), Pj.shape).copy()
            A[:, :, 0] -= g  # I - K H (Joseph form, as filterpy)
            self._P[upd] = A @ Pj @ A.transpose(0, 2, 1) + r * g[:, :, None] * g[:, None, :]
        start = ~on & obs  # first observation: position at z, velocity 0
        if start.any():
            self._x[start] = 0.0
            self._x[start, :, 0] = z[start]
            self._P[start] = np.diag([r, self.spread])
            self._on[start] = True

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        L = self.n_leads
        at = {h: i for i, h in enumerate(self.leads)}
        F, Q, r = self._F, self._Q, self.r
        J = self._x.shape[0]
        x, Pj = self._x.copy(), self._P.copy()
        means = np.empty((J, L, 3))
        var = np.empty((J, L))
        for h in range(1, self.horizon + 1):
            x = x @ F.T
            Pj = F @ Pj @ F.T + Q
            if h in at:
                means[:, at[h]] = x[:, :, 0]
                var[:, at[h]] = Pj[:, 0, 0] + r
        means[~self._on] = np.nan
        covs = var[:, :, None, None] * np.eye(3)
        return means.reshape(J, 3 * L), covs
