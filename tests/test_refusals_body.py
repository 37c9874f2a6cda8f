"""Bad input to the whole-body side, the conformal calibrator and the Stone Soup plugin
(issue 23: the cases an independent sweep found silent, unclear or a traceback).

Every case must raise TypeError or ValueError naming the argument; where an object was
made first, its state must be unchanged (:func:`~tests.predictor_zoo.assert_same_state`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from nnrls.data import generate_ti
from nnrls.data.body import BodySet, BodyTrial
from nnrls.predictors import ParticlePredictor, StaticNetworkPredictor
from nnrls.predictors.body import BodyRLSPredictor, body_windows
from nnrls.predictors.body_kinematic import BodyConstantVelocity, BodyKalmanCV
from nnrls.predictors.conformal import ConformalCalibrator, ConformalPredictor
from nnrls.predictors.kalman import KalmanPredictor
from tests.predictor_zoo import assert_same_state
from tests.predictors.test_predictors import NET
from tests.predictors.test_simlpe import _bodies, _weights

JOINTS = ("a", "b", "c")


def P(T: int = 30) -> np.ndarray:
    return 0.1 * np.sin(np.arange(T)[:, None, None] / 5.0 + np.arange(9).reshape(1, 3, 3))


def trial(**kw: Any) -> BodyTrial:
    args: dict[str, Any] = {"positions": P(), "label": 1, "trial_id": "t", "joints": JOINTS}
    args.update(kw)
    return BodyTrial(**args)


TRIALS: list[tuple[str, Callable[[], Any], str]] = [
    ("huge positions", lambda: trial(positions=P() * 1e200), "positions"),
    ("complex positions", lambda: trial(positions=P() + 0j), "positions"),
    ("text positions", lambda: trial(positions=P().astype(str)), "positions"),
    ("bool label", lambda: trial(label=True), "label"),
    ("float label", lambda: trial(label=1.5), "label"),
    ("text label", lambda: trial(label="x"), "label"),
    ("negative fps", lambda: trial(fps=-1.0), "fps"),
    ("nan fps", lambda: trial(fps=float("nan")), "fps"),
    ("text fps", lambda: trial(fps="120"), "fps"),
    ("repeated joints", lambda: trial(joints=("a", "a", "c")), "joints"),
    ("empty trial id", lambda: trial(trial_id=""), "trial_id"),
    ("repeated trial ids", lambda: BodySet([trial(), trial()]), "trial ids"),
    ("an array in a set", lambda: BodySet([P()]), "BodyTrial"),  # type: ignore[list-item]
]


@pytest.mark.parametrize(("case", "make", "name"), TRIALS, ids=[c[0] for c in TRIALS])
def test_whole_body_trials_take_only_what_a_one_joint_trial_takes(
    case: str, make: Callable[[], Any], name: str
) -> None:
    with pytest.raises((TypeError, ValueError), match=name):
        make()


def fits() -> list[tuple[str, Any]]:
    one_joint = generate_ti(trials_per_class=2, seed=0)
    return [("text", "cmu-body"), ("none", None), ("arrays", [P()]), ("one-joint", one_joint),
            ("empty", BodySet([]))]  # fmt: skip


@pytest.mark.parametrize(
    "make",
    [
        lambda: BodyConstantVelocity(),
        lambda: BodyKalmanCV(),
        lambda: BodyRLSPredictor(NET, F0=1.0, var_w=np.eye(9) * 1e-4),
    ],
    ids=["const-velocity", "kalman-cv", "rls"],
)
@pytest.mark.parametrize(("what", "train"), fits(), ids=[f[0] for f in fits()])
def test_body_fits_check_their_training_set(
    make: Callable[[], Any], what: str, train: Any
) -> None:
    pred = make()
    before = copy.deepcopy(pred)
    with pytest.raises((TypeError, ValueError), match="train"):
        pred.fit(train)
    assert_same_state(before, pred)


OPTIONS: list[tuple[str, Callable[[], Any], str]] = [
    ("kalman q huge", lambda: BodyKalmanCV(q=1e300), "q"),
    ("kalman spread huge", lambda: BodyKalmanCV(spread=1e300), "spread"),
    ("horizon huge", lambda: BodyConstantVelocity(horizon=10**12), "horizon"),
    ("n_past huge", lambda: BodyConstantVelocity(n_past=10**12), "n_past"),
    ("one-joint horizon huge", lambda: KalmanPredictor(horizon=10**12), "horizon"),
    ("rls no network", lambda: BodyRLSPredictor(None), "feature_map"),  # type: ignore[arg-type]
    ("rls text scales", lambda: BodyRLSPredictor(NET, scales=["1", "2", "3"]), "scales"),
    ("rls huge scales", lambda: BodyRLSPredictor(NET, scales=[1e300] * 3), "scales"),
    ("rls F0 huge", lambda: BodyRLSPredictor(NET, F0=1e300), "F0"),
    ("windows stride 0", lambda: body_windows(_bodies(np.random.default_rng(0)), 3, 3, 0),
     "stride"),
    ("calibrator huge", lambda: ConformalCalibrator(10**9), "n_leads"),
    ("rls F0 matrix", lambda: BodyRLSPredictor(NET, F0=np.eye(3)), "F0"),  # type: ignore[arg-type]
    ("set of None", lambda: BodySet(None), "trials"),  # type: ignore[arg-type]
    ("windows of None", lambda: body_windows(None, 3, 3), "trials"),
    ("static network text", lambda: StaticNetworkPredictor("x"), "feature_map"),  # type: ignore[arg-type]
    ("particle network text", lambda: ParticlePredictor(feature_map="x"), "feature_map"),  # type: ignore[arg-type]
    ("warm start text", lambda: ConformalPredictor(KalmanPredictor(), warm_start=["2"] * 3),
     "warm_start"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "make", "name"), OPTIONS, ids=[c[0] for c in OPTIONS])
def test_options_out_of_range_are_refused_when_made(
    case: str, make: Callable[[], Any], name: str
) -> None:
    with pytest.raises((TypeError, ValueError), match=name):
        make()


def test_body_run_trial_refuses_a_label_the_network_cannot_take() -> None:
    pred = BodyRLSPredictor(NET, F0=1.0, var_w=np.eye(9) * 1e-4)
    with pytest.raises(ValueError, match="label must be an integer within"):
        pred.run_trial(P(), 10**20)
    with pytest.raises(ValueError, match="J >= 1"):
        pred.run_trial(np.zeros((30, 0, 3)), 1)
    with pytest.raises(ValueError, match="T, J >= 1"):  # an empty trial (was an empty result)
        pred.run_trial(np.zeros((0, 3, 3)), 1)


@pytest.mark.parametrize(
    ("scores", "issued", "mask", "name"),
    [([float("nan")], [1.0], [True], "scores"), ([-5.0], [1.0], [True], "scores"),
     ([1.0], [-1.0], [True], "issued"), ([1.0], [float("nan")], [True], "issued"),
     ([1.0], [1.0], ["no"], "mask"), ([1.0], [1.0], [2], "mask"),
     (["a"], [1.0], [True], "scores"), ([1e300], [1.0], [True], "scores")],
)  # fmt: skip
def test_the_calibrator_refuses_bad_scores_and_keeps_its_state(
    scores: Any, issued: Any, mask: Any, name: str
) -> None:
    cal = ConformalCalibrator(1, window=50)
    for _ in range(30):
        cal.update([1.0], cal.scales.copy(), [True])
    before = copy.deepcopy(cal)
    with pytest.raises((TypeError, ValueError), match=name):
        cal.update(scores, issued, mask)
    assert_same_state(before, cal)


def test_simlpe_checks_its_weights_covariance_and_skeleton() -> None:
    from nnrls.predictors.simlpe import SiMLPePredictor, SiMLPeWeights

    w = _weights(np.random.default_rng(0))
    J, L = w.n_joints, len(w.leads)
    with pytest.raises(ValueError, match="cov"):  # not positive semi-definite
        SiMLPePredictor(w, cov=-np.ones((J, L, 1, 1)) * np.eye(3))
    fields = {f: getattr(w, f) for f in ("w_in", "b_in", "w_blocks", "b_blocks", "ln_alpha",
                                         "ln_beta", "w_out", "b_out", "leads")}  # fmt: skip
    for bad, name in (({"w_in": None}, "w_in"), ({"b_out": w.b_out + 1j}, "b_out"),
                      ({"w_out": w.w_out * 1e300}, "w_out")):  # fmt: skip
        with pytest.raises((TypeError, ValueError), match=name):
            SiMLPeWeights(**{**fields, **bad})
    four = _bodies(np.random.default_rng(1), J=4)
    with pytest.raises(ValueError, match="joints"):
        SiMLPePredictor(w).fit(four)


def test_a_kalman_fit_on_trials_without_valid_frames_is_refused_not_left_at_its_start() -> None:
    """On all-NaN trials the fit kept its starting q = 1e-5, r = 1e-6 without a word
    (one joint and whole body): nothing was fitted, and now it says so."""
    from nnrls.data import Trajectory, TrajectorySet
    from nnrls.predictors.body_kinematic import BodyZeroVelocity

    J = ("a", "b")
    empty = BodySet(
        [BodyTrial(np.full((20, 2, 3), np.nan), 1, f"t{i}", J, fps=30.0) for i in range(3)], "e"
    )
    for pred in (BodyKalmanCV(), BodyConstantVelocity(), BodyZeroVelocity()):
        before = copy.deepcopy(vars(pred))
        with pytest.raises(ValueError, match=r"valid frames|no complete windows"):
            pred.fit(empty)
        assert_same_state(before, vars(pred))
    nan = TrajectorySet(
        [Trajectory(np.full((20, 3), np.nan), 1, f"t{i}", fps=30.0) for i in range(3)], "e"
    )
    kf = KalmanPredictor("cv")
    with pytest.raises(ValueError, match="3 or more valid frames"):
        kf.fit(nan)
    assert (kf.q, kf.r) == (1e-5, 1e-6)
    from nnrls.predictors import ConstantVelocityPredictor, ZeroVelocityPredictor

    for one in (ConstantVelocityPredictor(), ZeroVelocityPredictor()):  # was "cannot reshape"
        with pytest.raises(ValueError, match=r"train holds no complete window.*6 consecutive"):
            one.fit(nan)
        assert one.cov is None
