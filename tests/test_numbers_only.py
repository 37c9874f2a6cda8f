"""Only real numbers of finite magnitude get in, and sizes and sets are checked at the door.

The cases an independent bad-input sweep found silent or unclear (issue 23), one test id
per case: text, masked arrays and dates parsed as numbers; magnitudes over 1e30 set
through attributes, options and saved states; options that failed only later; sizes that
ended in a MemoryError; fits on things that are not trajectory sets; empty trials; labels
too large for the networks' inputs. Every refusal names its argument and leaves the
object as it was.
"""

from __future__ import annotations

import pickle
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from nnrls.data import Trajectory, TrajectorySet, generate_ti
from nnrls.features import AffineFeatureMap, MLPFeatureMap
from nnrls.filters import LinearRLSPAAFilter, RLSPAAConfig, RLSPAAFilter
from nnrls.predictors import ConstantVelocityPredictor, KalmanPredictor, SemiAdaptivePredictor

N, M = 5, 3


def warm() -> RLSPAAFilter:
    f = RLSPAAFilter(N, M, var_w=1e-3)
    g = np.random.default_rng(0)
    for _ in range(5):
        phi = np.append(g.normal(size=N - 1), 1.0)
        f.step(g.normal(size=M) * 0.1, phi)
    return f


def net() -> MLPFeatureMap:
    g = np.random.default_rng(1)
    return MLPFeatureMap(
        [(g.normal(size=(11, 4)), np.zeros(4))], (g.normal(size=(4, 9)), np.zeros(9))
    )


FILTER_CASES: dict[str, tuple[Callable[[RLSPAAFilter], Any], type, str]] = {
    "phi-text": (
        lambda f: f.step(np.zeros(M), ["0.5"] * N),
        TypeError,
        "phi must hold numbers, got text",
    ),
    "z-masked": (
        lambda f: f.step(
            np.ma.masked_array(np.zeros(M), np.array([True, False, False])), np.ones(N)
        ),
        TypeError,
        "z must hold numbers, got a masked array",
    ),
    "phi-dates": (
        lambda f: f.update(np.zeros(M), np.array(["2020-01-01"] * N, dtype="datetime64[D]")),
        TypeError,
        "phi must hold numbers, got dates",
    ),
    "R-text": (
        lambda f: f.update(np.zeros(M), np.ones(N), R="1e-3"),
        TypeError,
        "R must hold numbers",
    ),
    "W-bool": (lambda f: setattr(f, "W", True), TypeError, "W must hold numbers, got booleans"),
    "W-huge": (lambda f: setattr(f, "W", 1e200), ValueError, "magnitude at most 1e+30"),
    "theta-huge": (
        lambda f: setattr(f, "theta", np.full((M, N), 1e200)),
        ValueError,
        "theta must be finite with magnitude",
    ),
    "gain-text": (lambda f: setattr(f, "gain", "eye"), TypeError, "gain must hold numbers"),
    "predict-measurement-huge-phi": (
        lambda f: f.predict_measurement(np.full(N, 1e31)),
        ValueError,
        "phi must be finite with magnitude at most 1e+30",
    ),
    "n-resets-read-only": (lambda f: setattr(f, "n_resets", 5), AttributeError, "n_resets"),
    "batch-scalar": (
        lambda f: f.batch_filter(0.1, np.ones((3, N))),
        TypeError,
        "zs must be a sequence of rows",
    ),
    "batch-empty": (
        lambda f: f.batch_filter(np.zeros((0, M)), np.zeros((0, N))),
        ValueError,
        "at least 1",
    ),
    "state-missing-n-changes": (
        lambda f: f.load_state_dict({k: v for k, v in f.state_dict().items() if k != "n_changes"}),
        ValueError,
        "n_changes",
    ),
    "state-huge-theta": (
        lambda f: f.load_state_dict({**f.state_dict(), "theta": np.full((1, M, N), 1e200)}),
        ValueError,
        "state['theta'] must be finite with magnitude",
    ),
}


@pytest.mark.parametrize("case", list(FILTER_CASES), ids=list(FILTER_CASES))
def test_a_filter_refuses_and_stays_as_it_was(case: str) -> None:
    call, err, text = FILTER_CASES[case]
    f = warm()
    before = pickle.dumps(f.state_dict())
    with pytest.raises(err, match=re.escape(text)):
        call(f)
    assert pickle.dumps(f.state_dict()) == before


@pytest.mark.parametrize(
    ("options", "text"),
    [
        ({"F0": float("nan")}, "F0 must be in"),
        ({"F0": -1.0}, "F0 must be in"),
        ({"F0": 1e-320}, "F0 must be in"),
        ({"F0": 1e200}, "F0 must be in"),
        ({"var_w": -1.0}, "var_w must be in"),
        ({"var_w": float("inf")}, "var_w must be in"),
        ({"F0": "1000"}, "F0 must hold numbers, got text"),
    ],
    ids=[
        "F0-nan",
        "F0-negative",
        "F0-denormal",
        "F0-huge",
        "var_w-negative",
        "var_w-inf",
        "F0-text",
    ],
)
def test_options_are_refused_when_given_not_when_used(options: dict[str, Any], text: str) -> None:
    with pytest.raises((TypeError, ValueError), match=text):
        RLSPAAConfig(**options)


@pytest.mark.parametrize(
    ("sizes", "text"),
    [((10**7, 3, None, 10), "would hold"), ((5, 3, None, 10**12), "window must be an integer <=")],
    ids=["features", "window"],
)
def test_sizes_that_cannot_be_held_are_refused_before_allocating(
    sizes: tuple[Any, ...], text: str
) -> None:
    n, m, J, window = sizes
    with pytest.raises(ValueError, match=text):
        RLSPAAFilter(n, m, J, window=window)


def test_the_linear_filter_refuses_huge_measurements_and_missing_state_keys() -> None:
    lf = LinearRLSPAAFilter(2, 1)
    with pytest.raises(ValueError, match="z must be finite with magnitude"):
        lf.step([1e200], [[1.0, 0.0]])
    d = lf.state_dict()
    del d["n_changes"]
    with pytest.raises(ValueError, match="n_changes"):
        lf.load_state_dict(d)


TRAIN = generate_ti(trials_per_class=2, samples=40, seed=0)


@pytest.mark.parametrize(
    ("train", "err", "text"),
    [
        (None, TypeError, "train must be a TrajectorySet"),
        ("ti", TypeError, "train must be a TrajectorySet"),
        (np.zeros((10, 3)), TypeError, "train must be a TrajectorySet"),
        ([np.zeros((10, 3))], TypeError, "train must hold Trajectory objects"),
        ([], ValueError, "train holds no trial"),
    ],
    ids=["none", "text", "array", "list-of-arrays", "empty"],
)
@pytest.mark.parametrize(
    "make",
    [
        lambda: KalmanPredictor("cv"),
        lambda: ConstantVelocityPredictor(),
        lambda: SemiAdaptivePredictor(net()),
    ],
    ids=["kalman", "const-velocity", "semi-adaptive"],
)
def test_fits_need_a_trajectory_set(
    train: Any, err: type, text: str, make: Callable[[], Any]
) -> None:
    pred = make()
    before = pickle.dumps(pred)
    with pytest.raises(err, match=text):
        pred.fit(train)
    assert pickle.dumps(pred) == before


def test_an_empty_trial_and_a_label_too_large_for_the_network_are_refused() -> None:
    pred = SemiAdaptivePredictor(net()).fit(TrajectorySet([t for t in TRAIN], "ti"))
    with pytest.raises(ValueError, match="at least one frame"):
        pred.run_trial(np.zeros((0, 3)), 1)
    with pytest.raises(ValueError, match="label must be an integer within"):
        pred.start(10**20)
    with pytest.raises(TypeError, match="position must hold numbers, got text"):
        pred.start(1)
        pred.observe(["1", "2", "3"])


def mlp(W1: Any, **kwargs: Any) -> MLPFeatureMap:
    return MLPFeatureMap([(W1, np.zeros(4))], (np.ones((4, 9)), np.zeros(9)), **kwargs)


@pytest.mark.parametrize(
    ("make", "err", "text"),
    [
        (lambda: mlp(np.full((11, 4), np.nan)), ValueError, "hidden layer 0 W must be finite"),
        (lambda: mlp(np.full((11, 4), 1e200)), ValueError, "magnitude at most"),
        (lambda: mlp(np.full((11, 4), "1")), TypeError, "must hold numbers, got text"),
        (lambda: mlp(np.ones((11, 4)), input_scale=np.zeros(11)), ValueError, "input_scale"),
        (lambda: AffineFeatureMap(11, 9, theta=np.full((9, 12), np.nan)), ValueError, "theta"),
        (lambda: SemiAdaptivePredictor("net"), TypeError, "feature_map must be"),  # type: ignore[arg-type]
        (lambda: KalmanPredictor("cv", q=1e200), ValueError, "q must be in"),
    ],
    ids=["nan-weights", "huge-weights", "text-weights", "zero-scale", "affine-nan", "not-a-map",
         "kalman-q"],
)  # fmt: skip
def test_networks_and_predictors_refuse_bad_parts_when_built(
    make: Callable[[], Any], err: type, text: str
) -> None:
    with pytest.raises(err, match=text):
        make()


def test_a_list_of_trajectories_fits_as_the_set_does() -> None:
    trials = [Trajectory(t.positions, t.label, t.trial_id) for t in TRAIN]
    a = KalmanPredictor("cv").fit(trials).run_trial(TRAIN[0].positions, 1)
    b = KalmanPredictor("cv").fit(TRAIN).run_trial(TRAIN[0].positions, 1)
    np.testing.assert_array_equal(a.means, b.means)


@pytest.mark.parametrize(
    ("name", "value", "err"),
    [("state", None, TypeError), ("consts", 1, TypeError), ("n_outputs", -1, ValueError),
     ("on_divergence", "ignore", ValueError)],
    ids=["state", "consts", "n_outputs", "on_divergence"],
)  # fmt: skip
def test_the_mekf_keeps_the_kinds_of_its_attributes(name: str, value: Any, err: type) -> None:
    from nnrls.filters import MEKFFilter
    from tests.filters.test_mekf import _layers

    f = MEKFFilter(_layers(np.random.default_rng(0)))
    before = pickle.dumps(f)
    with pytest.raises(err, match=name):
        setattr(f, name, value)
    assert pickle.dumps(f) == before


@pytest.mark.parametrize(
    ("name", "value", "err"),
    [("k", "x", ValueError), ("n", 0, ValueError), ("passes", -1, ValueError),
     ("settings", None, TypeError)],
    ids=["k", "n", "passes", "settings"],
)  # fmt: skip
def test_the_identifier_keeps_the_kinds_of_its_attributes(
    name: str, value: Any, err: type
) -> None:
    from nnrls.filters import IdentifierFilter

    g = np.random.default_rng(0)
    f = IdentifierFilter(g.normal(size=(5, 4)), g.normal(size=(4, 3)), passes=1)
    with pytest.raises(err, match=name):
        setattr(f, name, value)
