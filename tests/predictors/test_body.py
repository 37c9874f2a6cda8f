"""Whole-body predictors against their one-joint references, and the cmu-body data."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from nnrls.data.body import JOINT_GROUPS, BodyTrial, load_cmu_body
from nnrls.evaluation.body import score_body
from nnrls.evaluation.body_selection import body_folds, take_of
from nnrls.features import MLPFeatureMap
from nnrls.predictors import ConstantVelocityPredictor, KalmanPredictor, SemiAdaptivePredictor
from nnrls.predictors.body import (
    BodyConstantVelocity,
    BodyKalmanCV,
    BodyPredictor,
    BodyRLSPredictor,
    body_windows,
)

from ..conftest import require_data_dir


def _walk(rng: np.random.Generator, T: int = 60, J: int = 4) -> np.ndarray:
    steps = 0.01 * np.cumsum(rng.normal(size=(T, J, 3)), axis=0)
    out: np.ndarray = np.cumsum(steps, axis=0) * 0.1 + rng.normal(size=(1, J, 3))
    return out


def _net(rng: np.random.Generator) -> MLPFeatureMap:
    N, M, H = 3, 3, 8
    return MLPFeatureMap(
        hidden=[(rng.normal(size=(3 * (N - 1) + 2, H)) * 0.3, rng.normal(size=H) * 0.1)],
        last=(rng.normal(size=(H, 3 * M)) * 0.1, rng.normal(size=3 * M) * 0.01),
        n_past=N,
        inputs="relative",
        targets="residual",
    )


def test_body_kalman_equals_the_kalman_predictor_joint_by_joint(rng: np.random.Generator) -> None:
    P = _walk(rng)
    P[10:13, 1] = np.nan  # a dropout of one joint
    body = BodyKalmanCV(q=3e-6, r=2e-7).run_trial(P)
    for j in range(P.shape[1]):
        ref = KalmanPredictor("cv", q=3e-6, r=2e-7).run_trial(P[:, j], label=1)
        rows = np.isin(body.times, ref.times)
        sel = np.isin(ref.times, body.times)
        np.testing.assert_allclose(body.means[rows, j], ref.means[sel], rtol=0, atol=1e-12)
        for h in range(3):
            blk = ref.covs[sel][:, 3 * h : 3 * h + 3, 3 * h : 3 * h + 3]
            np.testing.assert_allclose(body.covs[rows, j, h], blk, rtol=1e-10, atol=1e-18)


def test_body_constant_velocity_equals_the_one_joint_predictor(rng: np.random.Generator) -> None:
    P = _walk(rng)
    trial = BodyTrial(P, 1, "t", tuple(f"j{i}" for i in range(4)))
    body = BodyConstantVelocity().fit([trial]).run_trial(P)
    for j in range(4):
        one = ConstantVelocityPredictor(cov=np.eye(9)).run_trial(P[:, j], label=1)
        sel = np.isin(one.times, body.times)
        np.testing.assert_allclose(body.means[:, j], one.means[sel], atol=1e-15)


def test_body_rls_equals_separate_semi_adaptive_predictors(rng: np.random.Generator) -> None:
    net = _net(rng)
    P = _walk(rng, T=80)
    W = np.eye(9) * 1e-4
    body = BodyRLSPredictor(net, F0=0.5, var_w=W, lam1=0.99).run_trial(P, label=2)
    for j in range(P.shape[1]):
        one = SemiAdaptivePredictor(net, F0=0.5, var_w=W, lam1=0.99).run_trial(P[:, j], label=2)
        sel = np.isin(one.times, body.times)
        np.testing.assert_allclose(body.means[:, j], one.means[sel], rtol=0, atol=1e-12)
        for h in range(3):
            blk = one.covs[sel][:, 3 * h : 3 * h + 3, 3 * h : 3 * h + 3]
            np.testing.assert_allclose(body.covs[:, j, h], blk, rtol=1e-10, atol=1e-16)


def test_body_rls_kept_across_trials_learns_from_their_last_frames_as_one_joint_does(
    rng: np.random.Generator,
) -> None:
    """Every frame is observed, the last M too (whose targets close the last rows'
    adaptations): with the state kept, the second trial equals the one-joint predictors'."""
    net = _net(rng)
    A, B = _walk(rng, T=50), _walk(rng, T=40)
    W = np.eye(9) * 1e-4
    body = BodyRLSPredictor(net, F0=0.5, var_w=W, lam1=0.99, reset="keep")
    body.run_trial(A, label=1)
    second = body.run_trial(B, label=1)
    for j in range(A.shape[1]):
        one = SemiAdaptivePredictor(net, F0=0.5, var_w=W, lam1=0.99, reset="keep")
        one.run_trial(A[:, j], label=1)
        ref = one.run_trial(B[:, j], label=1)
        sel = np.isin(ref.times, second.times)
        np.testing.assert_allclose(second.means[:, j], ref.means[sel], rtol=0, atol=1e-12)


def test_body_rls_scales_the_covariance_per_horizon(rng: np.random.Generator) -> None:
    net = _net(rng)
    P = _walk(rng)
    W = np.eye(9) * 1e-4
    a = BodyRLSPredictor(net, F0=0.5, var_w=W).run_trial(P)
    b = BodyRLSPredictor(net, F0=0.5, var_w=W, scales=[1.0, 4.0, 9.0]).run_trial(P)
    np.testing.assert_allclose(b.means, a.means)
    for h, s in enumerate((1.0, 4.0, 9.0)):
        np.testing.assert_allclose(b.covs[:, :, h], s * a.covs[:, :, h])


def test_body_predictors_pickle_mid_run_and_leave_inputs_unchanged(
    rng: np.random.Generator,
) -> None:
    P = _walk(rng)
    P.setflags(write=False)
    pred = BodyRLSPredictor(_net(rng), F0=0.5, var_w=np.eye(9) * 1e-4, reset="keep")
    first = pred.run_trial(P)
    copy = pickle.loads(pickle.dumps(pred))
    np.testing.assert_array_equal(copy.run_trial(P).means, pred.run_trial(P).means)
    assert not np.array_equal(first.means, pred.run_trial(P).means)  # it kept adapting


def test_a_missing_joint_is_not_learnt_from_and_is_not_valid(rng: np.random.Generator) -> None:
    P = _walk(rng)
    P[20:25, 2] = np.nan
    res = BodyRLSPredictor(_net(rng), F0=0.5, var_w=np.eye(9) * 1e-4).run_trial(P)
    assert np.isfinite(res.means[:, [0, 1, 3]]).all()
    bad = ~res.valid[:, 2]
    assert bad.sum() > 0 and res.valid[:, [0, 1, 3]].all()
    assert np.isfinite(res.means[~bad, 2]).all()


def test_bad_input_raises_clearly(rng: np.random.Generator) -> None:
    with pytest.raises(ValueError, match=r"positions must have shape \(T, J, 3\)"):
        BodyConstantVelocity(cov=np.eye(9)).run_trial(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="scales"):
        BodyRLSPredictor(_net(rng), scales=[1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="var_w is not set"):
        BodyRLSPredictor(_net(rng)).run_trial(np.zeros((10, 2, 3)))
    with pytest.raises(ValueError, match="reset"):
        BodyRLSPredictor(_net(rng), reset="never")


def test_body_windows_and_scores(rng: np.random.Generator) -> None:
    joints = tuple(n for g in JOINT_GROUPS.values() for n in g)
    P = _walk(rng, T=20, J=len(joints))
    trial = BodyTrial(P, 1, "t", joints)
    S, X = body_windows([trial], 3, 3)
    assert S.shape == ((20 - 5) * len(joints), 11) and X.shape == (S.shape[0], 9)
    res = BodyConstantVelocity().fit([trial]).run_trial(P)
    rows = score_body([res], joints, 3)
    got = {(r["horizon"], r["joint"], r["metric"]) for r in rows}
    for g in ("all", *JOINT_GROUPS):
        for h in (1, 2, 3, "all"):
            assert {(h, g, "mpjpe_cm"), (h, g, "msee_cm2"), (h, g, "coverage95")} <= got
    e = res.errors[:, :, :3].reshape(-1, 3) * 100
    want = float(np.mean(np.linalg.norm(e, axis=1)))
    value = next(r["value"] for r in rows if r["horizon"] == 1 and r["joint"] == "all"
                 and r["metric"] == "mpjpe_cm")  # fmt: skip
    assert value == pytest.approx(want)


def test_cmu_body_has_31_joints_of_constant_bone_length() -> None:
    require_data_dir()
    body = load_cmu_body()
    assert len(body) == 20 and body[0].n_joints == 31 and body.joints[0] == "root"
    t = body[0]
    from nnrls.data.body import skeleton_bones

    for a, b in skeleton_bones():
        d = np.linalg.norm(t.joint(a) - t.joint(b), axis=1)
        assert np.ptp(d) < 1e-9
    folds = body_folds(body, 3)
    for fit, held in folds:
        # no take has segments on both sides of a fold
        assert not {take_of(body[i]) for i in fit} & {take_of(body[i]) for i in held}


@pytest.mark.parametrize("kind", ["cv", "kalman", "rls"])
def test_a_dropout_keeps_every_forecast_finite_and_widens_it(
    rng: np.random.Generator, kind: str
) -> None:
    P = _walk(rng, T=60)
    P[30:34, 1] = np.nan  # joint 1 lost for four frames
    pred: BodyPredictor
    if kind == "cv":
        pred = BodyConstantVelocity(cov=np.eye(9) * 1e-4)
    elif kind == "kalman":
        pred = BodyKalmanCV(q=3e-6, r=2e-7)
    else:
        pred = BodyRLSPredictor(_net(rng), F0=0.5, var_w=np.eye(9) * 1e-4)
    res = pred.run_trial(P)
    assert np.isfinite(res.means).all() and np.isfinite(res.covs).all()
    k = list(res.times)
    before, during = k.index(28), k.index(33)
    assert np.trace(res.covs[during, 1, 0]) > np.trace(res.covs[before, 1, 0])
    assert not res.valid[during, 1] and res.valid[during, 0]
