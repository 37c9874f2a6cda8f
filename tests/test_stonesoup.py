"""The Stone Soup plugin: a tracker of Stone Soup parts with an nnrls predictor (issue 23).

The scenario: held-out Kinect right-wrist trials at the data's rate (the median frame rate
of the training trials), each frame detected with probability 0.95 and 1 cm Gaussian
noise, plus Poisson(2) clutter points a frame, uniform in the trial's box widened by
20 cm. The same Stone Soup tracker (multi-measurement initiator, GNN association with a
Mahalanobis hypothesiser, Kalman updater, covariance deleter) runs once with Stone Soup's
constant-velocity ``KalmanPredictor`` (its noise fitted on the training trials) and once
with :class:`nnrls.stonesoup.NNRLSPredictor` backed by an nnrls RLS-PAA predictor fitted
on the same training trials. The error of a run: per frame, the distance of the main
track (the one updated with the most true detections) from the truth, cut off at 10 cm
(10 cm where it holds no state: lost), as an RMS over the frames.
"""

from __future__ import annotations

import datetime
import sys
import tomllib
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from .conftest import require_data_dir

pytest.importorskip("stonesoup")

from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
from stonesoup.deleter.error import CovarianceBasedDeleter
from stonesoup.hypothesiser.distance import DistanceHypothesiser
from stonesoup.initiator.simple import MultiMeasurementInitiator
from stonesoup.measures import Mahalanobis
from stonesoup.models.measurement.linear import LinearGaussian
from stonesoup.models.transition.linear import (
    CombinedLinearGaussianTransitionModel,
    ConstantVelocity,
)
from stonesoup.predictor.kalman import KalmanPredictor
from stonesoup.tracker.simple import MultiTargetTracker
from stonesoup.types.detection import Clutter, Detection
from stonesoup.types.state import GaussianState
from stonesoup.types.track import Track
from stonesoup.updater.kalman import KalmanUpdater

ROOT = Path(__file__).resolve().parent.parent
SIGMA, CUTOFF = 0.01, 0.10


def plugin() -> Any:
    """The module that Stone Soup loads as ``stonesoup.plugins.nnrls``, through the entry
    point that pyproject.toml declares (as ``stonesoup/plugins.py`` loads it)."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    value = meta["project"]["entry-points"]["stonesoup.plugins"]["nnrls"]
    module = EntryPoint(name="nnrls", value=value, group="stonesoup.plugins").load()
    sys.modules.setdefault("stonesoup.plugins.nnrls", module)
    return module


def scenario(P: np.ndarray, fps: float, seed: int) -> list[tuple[datetime.datetime, set[Any]]]:
    g = np.random.default_rng(seed)
    lo, hi = P.min(0) - 0.2, P.max(0) + 0.2
    start = datetime.datetime(2026, 1, 1)
    scans = []
    for k, p in enumerate(P):
        t = start + datetime.timedelta(seconds=k / fps)
        dets: set[Any] = set()
        if g.random() < 0.95:
            dets.add(Detection((p + SIGMA * g.normal(size=3)).reshape(3, 1), timestamp=t))
        for _ in range(g.poisson(2.0)):
            dets.add(Clutter(g.uniform(lo, hi).reshape(3, 1), timestamp=t))
        scans.append((t, dets))
    return scans


def track(predictor: Any, ndim: int, scans: list[Any]) -> tuple[set[Track], list[int]]:
    """Run the Stone Soup tracker with `predictor` on a state of `ndim` (3: position; 6:
    position and velocity per axis)."""
    mapping = [0, 1, 2] if ndim == 3 else [0, 2, 4]
    mm = LinearGaussian(ndim_state=ndim, mapping=mapping, noise_covar=SIGMA**2 * np.eye(3))
    updater = KalmanUpdater(mm)
    associator = GNNWith2DAssignment(
        DistanceHypothesiser(predictor, updater, Mahalanobis(), missed_distance=4)
    )
    deleter = CovarianceBasedDeleter(covar_trace_thresh=0.05 if ndim == 3 else 1.0,
                                     mapping=mapping)  # fmt: skip
    initiator = MultiMeasurementInitiator(
        prior_state=GaussianState(np.zeros((ndim, 1)), np.eye(ndim)),
        deleter=deleter, data_associator=associator, updater=updater,
        measurement_model=mm, min_points=3,
    )  # fmt: skip
    tracker = MultiTargetTracker(initiator=initiator, deleter=deleter, detector=iter(scans),
                                 data_associator=associator, updater=updater)  # fmt: skip
    tracks: set[Track] = set()
    for _, now in tracker:
        tracks |= now
    return tracks, mapping


def cutoff_errors(tracks: set[Track], mapping: list[int], scans: list[Any], P: np.ndarray) -> Any:
    def hits(t: Track) -> int:
        return sum(type(getattr(getattr(s, "hypothesis", None), "measurement", None))
                   is Detection for s in t.states)  # fmt: skip

    main = max(tracks, key=hits)
    at = {t: k for k, (t, _) in enumerate(scans)}
    err = np.full(len(P), CUTOFF)
    for s in main.states:
        k = at[s.timestamp]
        d = np.linalg.norm(np.asarray(s.state_vector, float).ravel()[mapping] - P[k])
        err[k] = min(CUTOFF, d)
    return err


def test_a_stone_soup_tracker_with_nnrls_beats_its_constant_velocity_kalman() -> None:
    require_data_dir()
    from nnrls.data import load_dataset, prepare
    from nnrls.predictors import AdaptiveLinearPredictor

    ss = plugin()
    train, test = load_dataset("kinect")
    train = prepare(train)
    fps = float(np.median([t.fps for t in train]))  # the data's rate
    q, _ = ss.fit_constant_velocity(train, fps)  # Stone Soup's CV noise, training trials only
    nn = ss.NNRLSPredictor(predictor=AdaptiveLinearPredictor(F0=1e-3).fit(train), fps=fps)
    kalman = KalmanPredictor(CombinedLinearGaussianTransitionModel([ConstantVelocity(q)] * 3))
    errors: dict[str, list[np.ndarray]] = {"nnrls": [], "kalman": []}
    for i, trial in enumerate(list(prepare(test))[:3]):
        P = np.asarray(trial.positions)
        scans = scenario(P, fps, seed=i)
        for name, pred, ndim in (("nnrls", nn, 3), ("kalman", kalman, 6)):
            tracks, mapping = track(pred, ndim, scans)
            errors[name].append(cutoff_errors(tracks, mapping, scans, P))
    rms = {k: 100 * float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in errors.items()}
    print(f"cut-off RMS track error: nnrls {rms['nnrls']:.2f} cm, kalman {rms['kalman']:.2f} cm")
    assert rms["nnrls"] < rms["kalman"]


def test_the_plugin_refuses_what_it_cannot_forecast() -> None:
    from stonesoup.types.state import State

    from nnrls.predictors import KalmanPredictor as NNKalman

    ss = plugin()
    with pytest.raises(TypeError, match="nnrls Predictor"):
        ss.NNRLSPredictor(predictor=object(), fps=30.0)
    with pytest.raises(ValueError, match="fps"):
        ss.NNRLSPredictor(predictor=NNKalman("cv", q=1e-4, r=1e-4), fps=0.0)
    pred = ss.NNRLSPredictor(predictor=NNKalman("cv", q=1e-4, r=1e-4), fps=30.0)
    t0 = datetime.datetime(2026, 1, 1)
    state = GaussianState(np.zeros((3, 1)), np.eye(3), timestamp=t0)
    with pytest.raises(TypeError, match="needs the track"):
        pred.predict(state, timestamp=t0)
    with pytest.raises(ValueError, match=r"0 or 1, 2, 3 frames ahead.*--lead-ms"):
        pred.predict(Track([state]), timestamp=t0 + datetime.timedelta(seconds=1))
    with pytest.raises(ValueError, match="before the track's last state"):  # not "--lead-ms"
        pred.predict(Track([state]), timestamp=t0 - datetime.timedelta(seconds=1))
    assert isinstance(state, State)


def test_the_plugin_warns_when_fps_is_not_the_fitted_rate() -> None:
    """A predictor fitted on 20 fps trials run at fps=30 forecasts the wrong lead times
    (was silent)."""
    import warnings

    from nnrls.data import generate_ti
    from nnrls.predictors import KalmanPredictor as NNKalman

    ss = plugin()
    kf = NNKalman("cv").fit(generate_ti(trials_per_class=2, seed=0))
    assert kf.fitted_fps == 20.0
    with pytest.warns(UserWarning, match="fitted on 20 fps"):
        ss.NNRLSPredictor(predictor=kf, fps=30.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ss.NNRLSPredictor(predictor=kf, fps=20.0)


def test_an_unseen_label_warns_once_not_once_per_track() -> None:
    import warnings

    from nnrls.predictors import KalmanPredictor as NNKalman
    from nnrls.predictors.labels import UnseenLabelWarning

    ss = plugin()
    kf = NNKalman("cv", q=1e-4, r=1e-4).set_labels({1: "walk", 2: "run"})
    t0 = datetime.datetime(2026, 1, 1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pred = ss.NNRLSPredictor(predictor=kf, fps=30.0, label="jump")
        for offset in (0.0, 1.0):
            dt = datetime.timedelta(seconds=1 / 30)
            states = [GaussianState(np.full((3, 1), offset + 0.01 * i), 1e-4 * np.eye(3),
                                    timestamp=t0 + i * dt) for i in range(5)]  # fmt: skip
            pred.predict(Track(states), timestamp=t0 + 5 * dt)
    unseen = [w for w in caught if issubclass(w.category, UnseenLabelWarning)]
    assert len(unseen) == 1, [str(w.message) for w in unseen]


def test_the_plugin_forecasts_at_gapped_lead_times_and_refuses_bad_states() -> None:
    """A model with lead times (2, 4) frames: 2 frames ahead is its first block (the
    plugin read blocks as 1..M: 1 frame ahead gave the 2-frame forecast, 4 failed)."""
    from nnrls.predictors import KalmanPredictor as NNKalman

    ss = plugin()
    kf = NNKalman("cv", q=1e-4, r=1e-6, horizon=(2, 4))
    pred = ss.NNRLSPredictor(predictor=kf, fps=30.0)
    t0 = datetime.datetime(2026, 1, 1)
    dt = datetime.timedelta(seconds=1 / 30)
    states = [GaussianState(np.array([[0.01 * i], [0.0], [0.0]]), 1e-6 * np.eye(3),
                            timestamp=t0 + i * dt) for i in range(6)]  # fmt: skip
    track = Track(states)
    for h in (2, 4):
        got = pred.predict(track, timestamp=t0 + (5 + h) * dt)
        assert abs(float(got.state_vector[0, 0]) - 0.01 * (5 + h)) < 2e-3, h
    with pytest.raises(ValueError, match="0 or 2, 4 frames ahead"):
        pred.predict(track, timestamp=t0 + 6 * dt)
    bad = Track([GaussianState(np.zeros((3, 1)), np.full((3, 3), np.nan), timestamp=t0)])
    with pytest.raises(ValueError, match="covar"):
        pred.predict(bad, timestamp=t0 + 2 * dt)
    with pytest.raises(ValueError, match="at least one state"):
        pred.predict(Track(), timestamp=t0)
    untimed = Track([GaussianState(np.zeros((3, 1)), np.eye(3))])
    with pytest.raises(ValueError, match="no timestamps"):
        pred.predict(untimed, timestamp=t0)


def test_the_plugin_says_the_label_and_lead_times_it_was_not_given() -> None:
    """The new-user trial: without label= the tracks ran as label 1 ('run') without a
    word; a --lead-ms 100 250 500 model, as the how-to suggested, stopped the documented
    tracker at its first step (1 frame ahead is not among its lead times)."""
    import warnings

    from nnrls.data import generate_ti
    from nnrls.predictors import KalmanPredictor as NNKalman

    ss = plugin()
    train = generate_ti(trials_per_class=2, seed=0)
    kf = NNKalman("cv").fit(train).set_labels({1: "run", 2: "walk"}, 2)
    said = r"run as label 2, the predictor's fallback \(its labels: 1 'run', 2 'walk'"
    with pytest.warns(UserWarning, match=said):
        p = ss.NNRLSPredictor(predictor=kf, fps=20.0)
    assert p.label == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ss.NNRLSPredictor(predictor=kf, fps=20.0, label="run")
    far = NNKalman("cv", horizon=(2, 5)).fit(train)
    with pytest.warns(UserWarning, match=r"forecasts \[2, 5\] frames ahead, not 1"):
        ss.NNRLSPredictor(predictor=far, fps=20.0)
