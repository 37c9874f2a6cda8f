"""Whole-body ellipsoids calibrated online per joint and lead (issue 21: coverage 0.94-0.96).

The reference is external: each issued 3 x 3 block is checked against scipy's chi-square
quantile, joint by joint, on a stream whose noise the base predictor understates by a
different factor for each joint."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.stats import chi2

from nnrls.predictors.body_conformal import BodyConformalPredictor
from nnrls.predictors.body_kinematic import BodyConstantVelocity


def stream(T: int, J: int, seed: int = 0) -> np.ndarray:
    """Random walks whose steps grow with the joint (joint j: (j + 1) cm)."""
    g = np.random.default_rng(seed)
    steps = g.normal(size=(T, J, 3)) * (0.01 * (np.arange(J) + 1))[None, :, None]
    return np.cumsum(steps, axis=0)


def covered(res, level: float = 0.95) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(J, L) fraction of valid frames whose target is inside the issued ellipsoid."""
    K, J, L = res.covs.shape[:3]
    e = (res.targets - res.means).reshape(K, J, L, 3)
    d2 = np.einsum("kjli,kjli->kjl", e, np.linalg.solve(res.covs, e[..., None])[..., 0])
    inside = d2 <= chi2.ppf(level, 3)
    return np.array([[inside[res.valid[:, j], j, i].mean() for i in range(L)] for j in range(J)])


def test_every_joint_and_lead_is_calibrated_where_the_base_is_not() -> None:
    P = stream(6000, 3)
    base = BodyConstantVelocity(horizon=2, cov=1e-6 * np.eye(6))  # 1 mm: far too small
    cp = BodyConformalPredictor(base, gamma=0.01)
    res = cp.run_trial(P)
    raw = base.run_trial(P)
    np.testing.assert_array_equal(res.means, raw.means)  # the means are the base's
    cover = covered(res)
    assert np.abs(cover - 0.95).max() <= 0.015, cover
    assert covered(raw).max() < 0.5
    cal = cp.calibrator
    assert cal is not None
    # the wrapper's own count is the external one
    assert np.allclose(cal.coverage.reshape(3, 2), cover, atol=0.002)
    # per joint: the larger joint steps get the larger scales
    scales = cal.scales.reshape(3, 2)
    assert (np.diff(scales[:, 0]) > 0).all()


def test_the_calibration_is_kept_across_trials_unless_reset() -> None:
    P = stream(800, 2, seed=1)
    base = BodyConstantVelocity(horizon=1, cov=1e-6 * np.eye(3))
    keep = BodyConformalPredictor(base, gamma=0.02)
    fresh = BodyConformalPredictor(base, gamma=0.02, reset="trial")
    for cp in (keep, fresh):
        cp.run_trial(P)
        cp.run_trial(P[:2])  # a trial too short to score anything
    assert keep.calibrator is not None and keep.calibrator.n_scored.sum() > 0
    assert fresh.calibrator is not None and fresh.calibrator.n_scored.sum() == 0
    # another skeleton restarts the calibration
    keep.run_trial(stream(50, 4))
    assert keep.calibrator.n_leads == 4


def test_pickles_and_refuses_bad_options() -> None:
    base = BodyConstantVelocity(horizon=2, cov=1e-6 * np.eye(6))
    cp = BodyConformalPredictor(base, gamma=0.05)
    P = stream(200, 2, seed=2)
    a = cp.run_trial(P)
    twin = pickle.loads(pickle.dumps(cp))
    np.testing.assert_array_equal(twin.run_trial(P).covs, cp.run_trial(P).covs)
    assert a.covs.shape == (len(a.times), 2, 2, 3, 3)
    with pytest.raises(TypeError, match="base must be a BodyPredictor"):
        BodyConformalPredictor(object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reset"):
        BodyConformalPredictor(base, reset="never")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gamma"):
        BodyConformalPredictor(base, gamma=0.0)
