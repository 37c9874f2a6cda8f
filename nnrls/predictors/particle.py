"""Particle-filter baselines: constant velocity, or the frozen network as the transition.

``motion="cv"``
    Particle state [position, velocity] (6-D), the constant-velocity model of
    :mod:`nnrls.predictors.kinematics` (process noise q, measurement noise r,
    fitted as for the Kalman filter). The M-step forecast propagates the particle
    mean and covariance through the linear model (exact for it, no sampling).
``motion="network"``
    Particle state: the last N positions; transition: the network's one-step forecast
    plus isotropic noise of variance q (fitted on the training windows' one-step
    residuals); the M-step forecast propagates the particles by sampling, with a
    random stream derived from the seed and the time, so that forecasting leaves the
    filter's own stream untouched.

Particles are moved by the optimal proposal p(x_k | x_{k-1}, z_k) and weighted by the
predictive likelihood p(z_k | x_{k-1}) (both Gaussian here; Doucet, Godsill and Andrieu
2000), which keeps the filter alive when the measurement noise is small. Systematic
resampling (filterpy's algorithm, :func:`systematic_resample`, with an explicit
generator) when the effective sample size falls below half the particles, followed by
roughening (a jitter of ``roughening`` times the particles' range times n^(-1/d);
Gordon, Salmond and Smith 1993). Every random draw comes from an explicit seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from .._validation import FloatArray, check_choice, check_int, check_range
from ..data.windows import Leads, input_vector, lead_frames
from ..features import FeatureMap
from .base import Predictor, network_dims, training_windows
from .kalman import KalmanPredictor
from .kinematics import gaussian_forecast, kinematic_model

__all__ = ["ParticlePredictor", "systematic_resample"]


def systematic_resample(weights: FloatArray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling, the algorithm of :func:`filterpy.monte_carlo.systematic_resample`.

    filterpy's function draws its offset from numpy's global random state; this one
    takes the offset from `rng`, so that a seeded filter is reproducible. Given the same
    offset both return the same indices (tested).
    """
    n = len(weights)
    positions = (rng.random() + np.arange(n)) / n
    cumulative = np.cumsum(weights)
    idx = np.searchsorted(cumulative, positions, side="right")
    return np.minimum(idx, n - 1)


@dataclass(frozen=True)
class _CVConstants:
    """The constant-velocity proposal's matrices (they depend on q and r only)."""

    key: tuple[float, float]
    F: FloatArray
    Q: FloatArray
    H: FloatArray
    R: FloatArray
    K: FloatArray
    root: FloatArray
    Q_root: FloatArray
    s2: float

    @classmethod
    def make(cls, q: float, r: float) -> _CVConstants:
        F, Q, H, R = kinematic_model(1, q, r)
        S = H @ Q @ H.T + R
        K = Q @ H.T @ np.linalg.inv(S)
        post = (np.eye(6) - K @ H) @ Q
        vals, vecs = np.linalg.eigh(0.5 * (post + post.T))
        root = vecs * np.sqrt(np.clip(vals, 0.0, None))
        qv, qw = np.linalg.eigh(Q)
        Q_root = qw * np.sqrt(np.clip(qv, 0.0, None))
        return cls((q, r), F, Q, H, R, K, root, Q_root, float(S[0, 0]))


class ParticlePredictor(Predictor):
    """A bootstrap particle filter forecasting the next M positions.

    Examples
    --------
    >>> pf = ParticlePredictor(n_particles=200, q=1e-6, r=1e-6, seed=1)
    >>> line = np.arange(12)[:, None] * np.array([[0.01, 0.0, 0.0]])
    >>> res = pf.run_trial(line, label=1)
    >>> bool(np.abs(res.errors).max() < 0.01)
    True
    """

    adaptive = False
    imputes = False

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {"motion": ("cv", "network")}

    def __init__(
        self,
        *,
        motion: Literal["cv", "network"] = "cv",
        feature_map: FeatureMap | None = None,
        n_particles: int = 1000,
        n_past: int | None = None,
        horizon: Leads | None = None,
        q: float = 1e-5,
        r: float = 1e-6,
        seed: int = 0,
        roughening: float = 0.2,
    ) -> None:
        if feature_map is not None:
            N, M = network_dims(feature_map, n_past, horizon)
        else:
            N, M = n_past or 3, lead_frames(horizon or 3)
        super().__init__(N, M)
        if motion == "network" and self.leads != tuple(range(1, self.horizon + 1)):
            raise ValueError(
                "motion='network' steps the network one frame at a time: it needs lead "
                f"times 1..M, got {list(self.leads)}"
            )
        self.roughening = check_range("roughening", roughening, 0.0, np.inf, high_open=True)
        check_choice("motion", motion, self._choices["motion"])
        if motion == "network" and feature_map is None:
            raise ValueError("motion='network' needs a feature_map")
        self.motion = motion
        self.feature_map = feature_map
        self.n_particles = check_int("n_particles", n_particles, 2)
        self.q = check_range("q", q, 0.0, np.inf, low_open=True, high_open=True)
        self.r = check_range("r", r, 0.0, np.inf, low_open=True, high_open=True)
        self.seed = check_int("seed", seed, 0)
        self.name = "particle-cv" if motion == "cv" else "particle-nn"
        self._trial = -1
        self.rng = np.random.default_rng(self.seed)
        self.particles: FloatArray | None = None
        self.weights: FloatArray | None = None
        self._cv_cache: _CVConstants | None = None

    def fit(
        self, train: Any, max_frames: int = 3000, kalman: KalmanPredictor | None = None
    ) -> ParticlePredictor:
        """Noise levels: q and r of a fitted CV Kalman filter, or the network's residuals.

        `kalman`, a constant-velocity :class:`KalmanPredictor` already fitted on the same
        trials, is used instead of fitting one again.
        """
        kf = kalman
        if kf is None:
            kf = KalmanPredictor("cv", n_past=self.n_past, horizon=self.leads)
            kf.fit(train, max_frames=max_frames)
        elif kf.model != "cv":
            raise ValueError(f"kalman must be a constant-velocity filter, got {kf.model!r}")
        self.r = kf.r
        if self.motion == "cv" or self.feature_map is None:
            self.q = kf.q
        else:
            S, X = training_windows(train, self.n_past, self.leads)
            res = X[:, :3] - self.feature_map.forward(S)[:, :3]
            self.q = max(float(np.mean(res**2)) - self.r, 1e-12)
        return self

    def _start(self) -> None:
        self._trial += 1
        self.rng = np.random.default_rng([self.seed, self._trial])
        self.particles = None
        self.weights = None

    # ------------------------------------------------------------------ dynamics
    def _transition(self, X: FloatArray, rng: np.random.Generator) -> FloatArray:
        """The network transition: the next position from the last N, plus noise q."""
        if self.feature_map is None:  # pragma: no cover - checked in __init__
            raise ValueError("no feature map")
        n = X.shape[0]
        S = input_vector(X, self._label)
        nxt = self.feature_map.forward(S)[:, :3] + rng.normal(scale=np.sqrt(self.q), size=(n, 3))
        return np.column_stack([X[:, 3:], nxt])

    def _propose(
        self, X: FloatArray, z: FloatArray, rng: np.random.Generator
    ) -> tuple[FloatArray, FloatArray]:
        """Sample the optimal proposal p(x_k | x_{k-1}, z_k); return log p(z_k | x_{k-1}).

        Both motion models have Gaussian noise entering linearly, so the proposal is
        Gaussian (Doucet, Godsill and Andrieu, 2000): with prior mean g(x_{k-1}) and
        noise covariance Q, ``K = Q H^T (H Q H^T + R)^-1``.
        """
        n = X.shape[0]
        r = self.r
        if self.motion == "cv":
            c = self._cv()
            mean = X @ c.F.T
            innov = z - mean @ c.H.T
            new = mean + innov @ c.K.T + rng.normal(size=(n, 6)) @ c.root.T
            s2 = c.s2
        else:
            if self.feature_map is None:  # pragma: no cover - checked in __init__
                raise ValueError("no feature map")
            g = self.feature_map.forward(input_vector(X, self._label))[:, :3]
            q = self.q
            innov = z - g
            pos = g + innov * (q / (q + r)) + rng.normal(size=(n, 3)) * np.sqrt(q * r / (q + r))
            new = np.column_stack([X[:, 3:], pos])
            s2 = q + r
        loglik = -0.5 * np.sum(innov**2, axis=1) / s2
        return new, loglik

    def _position(self, X: FloatArray) -> FloatArray:
        if self.motion == "cv":
            return X[:, [0, 2, 4]]
        return X[:, -3:]

    def _propagate(self, X: FloatArray, rng: np.random.Generator) -> FloatArray:
        """One step of the motion model without a measurement (a missing frame)."""
        if self.motion != "cv":
            return self._transition(X, rng)
        c = self._cv()
        out: FloatArray = X @ c.F.T + rng.normal(size=X.shape) @ c.Q_root.T
        return out

    def _cv(self) -> _CVConstants:
        """The constant-velocity model's matrices for the current (q, r), made once."""
        c = self._cv_cache
        if c is None or c.key != (self.q, self.r):
            c = _CVConstants.make(self.q, self.r)
            self._cv_cache = c
        return c

    def _observed(self) -> None:
        z = self._hist[-1]
        n = self.n_particles
        X: FloatArray
        seen = self._seen[-1]
        if self.particles is not None and not seen:
            # a missing frame: the particles move by the motion model, weights unchanged
            self.particles = self._propagate(self.particles, self.rng)
            return
        if self.particles is None:
            if not seen:
                return
            if self.motion == "cv":
                X = np.zeros((n, 6))
                X[:, [0, 2, 4]] = z + self.rng.normal(scale=np.sqrt(self.r), size=(n, 3))
                X[:, [1, 3, 5]] = self.rng.normal(scale=np.sqrt(self.q) * 10, size=(n, 3))
            else:
                if not self.frames_seen(self.k - self.n_past + 1, self.k):
                    return  # the network starts from a whole observed window
                win = np.concatenate(self._hist[-self.n_past :])
                X = win + self.rng.normal(scale=np.sqrt(self.r), size=(n, win.size))
            self.particles, self.weights = X, np.full(n, 1.0 / n)
            return
        if self.weights is None:  # pragma: no cover - set together with particles
            raise ValueError("no weights")
        X, loglik = self._propose(self.particles, z, self.rng)
        logw = np.log(self.weights) + loglik
        w = np.exp(logw - logw.max())
        w /= w.sum()
        if 1.0 / np.sum(w**2) < n / 2:
            idx = systematic_resample(w, self.rng)
            X, w = X[idx], np.full(n, 1.0 / n)
            # roughening (Gordon, Salmond and Smith, 1993): jitter of K E n^(-1/d),
            # E the particles' range per dimension, against sample impoverishment
            spread = np.ptp(X, axis=0) * self.roughening * n ** (-1.0 / X.shape[1])
            X = X + self.rng.normal(size=X.shape) * spread
        self.particles, self.weights = X, w

    @property
    def ready(self) -> bool:
        return len(self._hist) >= self.n_past and self.particles is not None

    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        if self.particles is None or self.weights is None:  # pragma: no cover - ready
            raise ValueError("no particles")
        X, w = self.particles, self.weights
        M = self.horizon
        if self.motion == "cv":
            c = self._cv()
            mu = w @ X
            D = X - mu
            P = (D * w[:, None]).T @ D
            return gaussian_forecast(c.F, c.Q, c.H, c.R, mu, P, self.leads)
        rng = np.random.default_rng([self.seed, self._trial, self.k, 1])
        idx = rng.choice(len(w), size=len(w), p=w)
        cur = X[idx]
        paths = []
        for _ in range(M):
            cur = self._transition(cur, rng)
            paths.append(self._position(cur))
        Y = np.concatenate(paths, axis=1) + rng.normal(scale=np.sqrt(self.r), size=(len(w), 3 * M))
        mean = Y.mean(axis=0)
        cov = np.cov(Y, rowvar=False)
        return mean, 0.5 * (cov + cov.T)
