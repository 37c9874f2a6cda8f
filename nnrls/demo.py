"""A small end-to-end demonstration: adaptive forecasting of a generated trajectory.

Used by ``nnrls demo``. A smooth 3-D trajectory whose speed changes half-way is forecast
M = 3 steps ahead by RLS-PAA on affine features of the last N = 3 positions, and the
forecast error and the coverage of the 95 % ellipsoids are printed: those of the filter's
own MSEE covariance as it is, and those of the same covariance calibrated online: one
scale per horizon, raised after each target (once it is known) that fell outside and
lowered slightly after each inside, so that the long-run share inside tends to 95 %
(stochastic approximation of the quantile, step `calibration_rate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import FloatArray
from .filters import RLSPAAFilter
from .gaussian import horizon_block


@dataclass(frozen=True)
class DemoResult:
    """Scores of :func:`run_demo`."""

    steps: int  #: scored forecasts
    rmse_cm: FloatArray  #: per horizon
    coverage95: FloatArray  #: per horizon, the MSEE ellipsoids as they are
    calibrated95: FloatArray  #: per horizon, calibrated online


def generated_trajectory(rng: np.random.Generator, T: int = 400, dt: float = 0.05) -> FloatArray:
    """A smooth hand-like path (metres) whose angular speed jumps from 2 to 3 rad/s at T/2.

    Positions ``[0.3 sin(psi), 0.2 cos(psi), 0.1 t]`` with the phase psi continuous,
    plus 2 mm Gaussian noise.
    """
    t = np.arange(T) * dt
    omega = np.where(np.arange(T) < T // 2, 2.0, 3.0)
    psi = np.concatenate([[0.0], np.cumsum(omega[:-1] * dt)])
    pos = np.column_stack([0.3 * np.sin(psi), 0.2 * np.cos(psi), 0.1 * t])
    out: FloatArray = pos + 0.002 * rng.normal(size=pos.shape)
    return out


def run_demo(
    seed: int = 0, n_past: int = 3, horizon: int = 3, calibration_rate: float = 0.1
) -> DemoResult:
    """Forecast a generated trajectory online and score it.

    Examples
    --------
    >>> res = run_demo(seed=1)
    >>> res.rmse_cm.shape, bool(abs(res.calibrated95 - 0.95).max() < 0.1)
    ((3,), True)
    """
    from scipy.stats import chi2

    rng = np.random.default_rng(seed)
    p = generated_trajectory(rng)
    n = 3 * n_past + 1
    f = RLSPAAFilter(n, 3 * horizon, lam1=0.98, F0=100.0, var_w=2 * 0.002**2, window=10)
    pending: list[tuple[int, FloatArray]] = []
    errors, raw, calibrated = [], [], []
    q = float(chi2.ppf(0.95, 3))
    scales = np.ones(horizon)
    known: list[tuple[int, FloatArray]] = []  # (k, squared distances) awaiting their targets
    for k in range(n_past - 1, len(p) - horizon):
        phi = np.append(p[k - n_past + 1 : k + 1].ravel(), 1.0)
        target = p[k + 1 : k + 1 + horizon].ravel()
        mean, cov = f.predict_measurement(phi)
        d2 = np.array([_mahalanobis2(mean, cov, target, h) for h in range(1, horizon + 1)])
        if k > 50:
            errors.append(target - mean)
            raw.append(d2 <= q)
            calibrated.append(d2 <= q * scales)
        known.append((k, d2))
        while known and known[0][0] + horizon <= k + 1:  # targets known by time k + 1
            outside = known.pop(0)[1] > q * scales
            scales *= np.exp(calibration_rate * (outside - 0.05))
        pending.append((k, phi))
        # causal: adapt on the pair whose whole target is known by time k + 1
        j, phi_j = pending[0]
        if j + horizon <= k + 1:
            pending.pop(0)
            f.step(p[j + 1 : j + 1 + horizon].ravel(), phi_j)
    err = np.asarray(errors).reshape(len(errors), horizon, 3)
    rmse = 100.0 * np.sqrt(np.mean(err**2, axis=(0, 2)))
    return DemoResult(len(err), rmse, np.mean(raw, axis=0), np.mean(calibrated, axis=0))


def _mahalanobis2(mean: FloatArray, cov: FloatArray, target: FloatArray, h: int) -> float:
    """Squared Mahalanobis distance of horizon h's target from its forecast."""
    m, C = horizon_block(mean, cov, h)
    d = target[3 * h - 3 : 3 * h] - m
    return float(d @ np.linalg.solve(C, d))


def format_demo(res: DemoResult) -> str:
    """Human-readable lines of a :class:`DemoResult`."""
    lines = [
        f"RLS-PAA on a generated trajectory, {res.steps} scored forecasts (causal); share of "
        "targets inside the 95 % ellipsoids of the MSEE covariance as it is, and calibrated "
        "online (one scale per horizon, from the targets known so far):"
    ]
    rows = zip(res.rmse_cm, res.coverage95, res.calibrated95, strict=True)
    for h, (r, c, cc) in enumerate(rows, start=1):
        lines.append(
            f"  horizon {h}: RMSE {r:6.3f} cm per axis   inside: {100 * c:5.1f} % as it is, "
            f"{100 * cc:5.1f} % calibrated"
        )
    return "\n".join(lines)
