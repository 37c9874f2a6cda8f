r"""Kalman-filter baselines: constant velocity and constant acceleration in 3-D.

Each axis follows a kinematic model of order 1 (CV: position, velocity) or 2 (CA: and
acceleration) with discrete white-noise process noise
(:func:`filterpy.common.Q_discrete_white_noise`, one sample per step) of variance q,
and positions are measured with noise variance r. The filter is
:class:`filterpy.kalman.KalmanFilter`. The forecast of the next M measured positions
is the joint Gaussian

.. math::

    \mathrm{Cov}(z_{k+i}, z_{k+j}) = H\Big(F^i P F^{jT}
        + \sum_{l=1}^{\min(i,j)} F^{i-l} Q F^{(j-l)T}\Big)H^T + \delta_{ij} R .

q and r are fitted on training trials by maximising the innovation log-likelihood
(:meth:`KalmanPredictor.fit`, scipy.optimize over log q and log r).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import block_diag
from scipy.optimize import minimize

from .._validation import FloatArray, check_range
from .predictor import Predictor

__all__ = ["KalmanPredictor", "innovation_loglik", "kinematic_model"]


def kinematic_model(
    order: int, q: float, r: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(F, Q, H, R)`` of a 3-D kinematic model, state ordered by axis.

    Examples
    --------
    >>> F, Q, H, R = kinematic_model(1, 1.0, 1.0)
    >>> F.shape, H.shape
    ((6, 6), (3, 6))
    """
    d = order + 1
    f1 = np.zeros((d, d))
    for i in range(d):
        for j in range(i, d):
            f1[i, j] = 1.0 / float(np.prod(np.arange(1, j - i + 1))) if j > i else 1.0
    F = block_diag(f1, f1, f1)
    Q = Q_discrete_white_noise(dim=d, dt=1.0, var=q, block_size=3, order_by_dim=True)
    H = np.zeros((3, 3 * d))
    for a in range(3):
        H[a, a * d] = 1.0
    return F, np.asarray(Q, dtype=float), H, r * np.eye(3)


def gaussian_forecast(
    F: FloatArray,
    Q: FloatArray,
    H: FloatArray,
    R: FloatArray,
    x: FloatArray,
    P: FloatArray,
    horizon: int,
) -> tuple[FloatArray, FloatArray]:
    """Joint mean and covariance of the next `horizon` measurements of a linear model.

    ``Cov(z_{k+i}, z_{k+j}) = H (F^i P F^jT + sum_l F^(i-l) Q F^(j-l)T) H^T + delta_ij R``.
    """
    M = horizon
    powers = [np.eye(F.shape[0])]
    for _ in range(M):
        powers.append(F @ powers[-1])
    d = H.shape[0]
    mean = np.concatenate([H @ powers[i] @ x for i in range(1, M + 1)])
    cov = np.zeros((d * M, d * M))
    for i in range(1, M + 1):
        for j in range(i, M + 1):
            S = powers[i] @ P @ powers[j].T
            for ll in range(1, i + 1):
                S = S + powers[i - ll] @ Q @ powers[j - ll].T
            block = H @ S @ H.T + (R if i == j else 0.0)
            cov[d * i - d : d * i, d * j - d : d * j] = block
            cov[d * j - d : d * j, d * i - d : d * i] = block.T
    return mean, cov


def _initial(order: int, z0: FloatArray, r: float, spread: float) -> tuple[FloatArray, FloatArray]:
    d = order + 1
    x = np.zeros(3 * d)
    x[::d] = z0
    P = np.eye(3 * d) * spread
    P[::d, ::d] = np.eye(3) * r
    return x, P


def innovation_loglik(
    positions: FloatArray, order: int, q: float, r: float, spread: float
) -> float:
    """Sum of the innovation log-likelihoods of one trajectory (the first sample initialises)."""
    F, Q, H, R = kinematic_model(order, q, r)
    x, P = _initial(order, positions[0], r, spread)
    total = 0.0
    for z in positions[1:]:
        x = F @ x
        P = F @ P @ F.T + Q
        y = z - H @ x
        S = H @ P @ H.T + R
        L = np.linalg.cholesky(S)
        sol = np.linalg.solve(L, y)
        total += -0.5 * (sol @ sol) - float(np.sum(np.log(np.diag(L)))) - 1.5 * np.log(2 * np.pi)
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ y
        IKH = np.eye(len(x)) - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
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

    def __init__(
        self,
        model: Literal["cv", "ca"] = "cv",
        *,
        n_past: int = 3,
        horizon: int = 3,
        q: float = 1e-5,
        r: float = 1e-6,
        spread: float = 1.0,
    ) -> None:
        super().__init__(n_past, horizon)
        if model not in ("cv", "ca"):
            raise ValueError(f"model must be 'cv' or 'ca', got {model!r}")
        self.model = model
        self.order = 1 if model == "cv" else 2
        self.name = f"kalman-{model}"
        self.q = check_range("q", q, 0.0, np.inf, low_open=True, high_open=True)
        self.r = check_range("r", r, 0.0, np.inf, low_open=True, high_open=True)
        self.spread = check_range("spread", spread, 0.0, np.inf, low_open=True, high_open=True)
        self.kf: KalmanFilter | None = None

    def fit(self, train: Any, max_frames: int = 3000) -> KalmanPredictor:
        """Maximise the innovation log-likelihood over (log q, log r) on training trials.

        At most `max_frames` frames of the training trials are used (whole trials, in
        order), to bound the cost.
        """
        trials, used = [], 0
        for tr in train:
            if len(tr) < 3:
                continue
            trials.append(np.asarray(tr.positions))
            used += len(tr)
            if used >= max_frames:
                break
        if not trials:
            raise ValueError("fit needs at least one training trajectory of 3 or more frames")

        def nll(params: FloatArray) -> float:
            q, r = np.exp(params)
            return -sum(innovation_loglik(p, self.order, q, r, self.spread) for p in trials)

        start = np.log([self.q, self.r])
        res = minimize(nll, start, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3})
        self.q, self.r = (float(v) for v in np.exp(res.x))
        return self

    def _start(self) -> None:
        self.kf = None

    def _observed(self) -> None:
        z = self._hist[-1]
        if self.kf is None:
            F, Q, H, R = kinematic_model(self.order, self.q, self.r)
            kf = KalmanFilter(dim_x=F.shape[0], dim_z=3)
            kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
            x, P = _initial(self.order, z, self.r, self.spread)
            kf.x, kf.P = x, P
            self.kf = kf
            return
        self.kf.predict()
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
            self.horizon,
        )
