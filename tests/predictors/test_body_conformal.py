"""Whole-body ellipsoids calibrated online per joint and lead (issue 21: coverage 0.94-0.96).

The reference is external: each issued 3 x 3 block is checked against scipy's chi-square
quantile, joint by joint, on a stream whose noise the base predictor understates by a
different factor for each joint."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.stats import chi2

from nnrls.predictors.body import BodyForecast
from nnrls.predictors.body_conformal import (
    BodyConformalPredictor,
    Radii,
    choose_step,
    replay_coverage,
)
from nnrls.predictors.body_kinematic import BodyConstantVelocity, BodyZeroVelocity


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


@pytest.mark.parametrize(("gamma", "early"), [(0.005, 0), (0.05, 0), (0.02, 25)])
def test_the_replay_gives_the_coverage_of_the_wrapper_run_online(gamma: float, early: int) -> None:
    """The replay on the raw base's forecasts (several trials, the calibration kept) gives
    the coverage the wrapper gets online, lead by lead; scored externally (scipy)."""

    trials = [stream(T, 3, seed=s) for s, T in ((2, 300), (3, 40), (4, 500))]
    base = BodyZeroVelocity(horizon=(1, 4, 9), cov=1e-4 * np.eye(9))  # 1 cm: too small
    cp = BodyConformalPredictor(base, gamma=gamma, early=early)
    online = [cp.run_trial(P) for P in trials]
    raw = [base.run_trial(P) for P in trials]
    want = np.concatenate([covered_rows(r) for r in online]).mean(axis=0)
    got = replay_coverage([raw], gamma=gamma, early=early)
    np.testing.assert_allclose(got, want, atol=1e-12)
    radii = [Radii.of(r) for r in raw]  # what a selection keeps: the same replay
    np.testing.assert_array_equal(replay_coverage([radii], gamma=gamma, early=early), got)
    e = raw[0].errors.reshape(*raw[0].valid.shape, 3, 3)  # (K, J, L, 3), L = 3 leads
    d2 = np.einsum("kjli,kjli->kjl", e, (np.linalg.inv(raw[0].covs) @ e[..., None])[..., 0])
    np.testing.assert_allclose(radii[0].d2[raw[0].valid], d2[raw[0].valid], rtol=1e-12)
    assert np.isnan(radii[0].d2[~raw[0].valid]).all()
    by_phase = replay_coverage([raw], gamma=gamma, early=early, phases=30)
    first = np.concatenate([covered_rows(r, rows=slice(0, 30)) for r in online]).mean(axis=0)
    np.testing.assert_allclose(by_phase[0], first, atol=1e-12)
    other = replay_coverage([raw], gamma=0.3)  # the step matters: not a trivial agreement
    assert np.abs(other - want).max() > 1e-6  # it depends on the step (a hit or more)


def test_every_forecast_with_a_target_in_the_trial_is_scored() -> None:
    """The last h_L frames of a trial have no forecast but are observed: the forecasts of
    the last rows are scored too (else the calibration never learns how the ends of
    trials are forecast), as many scored rounds per joint and lead as valid rows."""
    trials = [stream(T, 2, seed=s) for s, T in ((5, 60), (6, 45))]
    cp = BodyConformalPredictor(BodyZeroVelocity(horizon=(1, 5), cov=1e-4 * np.eye(6)))
    rows = sum(int(cp.run_trial(P).valid[:, 0].sum()) for P in trials)
    assert cp.calibrator is not None
    np.testing.assert_array_equal(cp.calibrator.n_scored, rows)


def covered_rows(res: BodyForecast, rows: slice = slice(None)) -> np.ndarray:
    """(valid rows, L) whether each valid target is inside its issued ellipsoid."""
    K, J, L = res.covs.shape[:3]
    e = (res.targets - res.means).reshape(K, J, L, 3)
    d2 = np.einsum("kjli,kjli->kjl", e, np.linalg.solve(res.covs, e[..., None])[..., 0])
    inside: np.ndarray = (d2 <= chi2.ppf(0.95, 3))[rows][res.valid[rows]]
    return inside


def test_the_first_frames_of_a_trial_are_calibrated_apart_with_early() -> None:
    """Trials whose first 40 frames are five times noisier: one calibration for every
    frame under-covers them; a calibration of their own (``early=40``) covers them."""
    g = np.random.default_rng(5)
    trials = []
    for _ in range(12):
        steps = g.normal(size=(200, 2, 3)) * 0.01
        steps[:40] *= 5.0
        trials.append(np.cumsum(steps, axis=0))
    base = BodyZeroVelocity(horizon=(1,), cov=1e-4 * np.eye(3))
    first = {}
    for early in (0, 40):
        cp = BodyConformalPredictor(base, gamma=0.05, early=early)
        first[early] = np.concatenate(
            [covered_rows(cp.run_trial(P), rows=slice(0, 37)) for P in trials]
        ).mean()
    assert first[0] < 0.85 and abs(first[40] - 0.95) < 0.03, first
    with pytest.raises(ValueError, match="early"):
        BodyConformalPredictor(base, early=-1)


def test_the_replay_restarts_on_a_new_skeleton_as_the_wrapper_does() -> None:
    """A run whose trials change the number of joints (review of issue 21's replay: it
    took the first trial's skeleton for the whole run and failed on the second)."""
    trials = [stream(300, 3, seed=2), stream(200, 5, seed=3), stream(250, 5, seed=6)]
    base = BodyZeroVelocity(horizon=(1, 4, 9), cov=1e-4 * np.eye(9))
    cp = BodyConformalPredictor(base, gamma=0.05)
    want = np.concatenate([covered_rows(cp.run_trial(P)).reshape(-1, 3) for P in trials]).mean(
        axis=0
    )
    got = replay_coverage([[base.run_trial(P) for P in trials]], gamma=0.05)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_a_phase_without_rows_has_no_coverage_and_does_not_choose_the_step() -> None:
    """A lead or phase no trial reaches is NaN in the replay (not a coverage of 0), and
    the step is chosen on the cells that have rows."""
    base = BodyZeroVelocity(horizon=(1, 4), cov=1e-4 * np.eye(6))
    raw = [base.run_trial(stream(60, 2, seed=s)) for s in (7, 8)]
    by_phase = replay_coverage([raw], gamma=0.05, phases=100)  # every row is in phase one
    assert np.isfinite(by_phase[0]).all() and np.isnan(by_phase[1]).all()
    (g, e), gap = choose_step([raw], [(0.005, 0), (0.05, 0)], phases=100)
    assert all(np.isfinite(v) and v < 0.9 for v in gap.values())
    assert gap[(g, e)] == min(gap.values())
