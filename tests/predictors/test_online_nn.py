"""MEKF and online-gradient predictors: they adapt, and their guards hold."""

from __future__ import annotations

import numpy as np
import pytest

from nnrls.data import make_windows
from nnrls.features import MLPFeatureMap
from nnrls.predictors import MEKFPredictor, OnlineGradientPredictor, StaticNetworkPredictor

from .test_predictors import NET, TRAIN, wiggle


def _fitted_net() -> MLPFeatureMap:
    """NET's hidden layers with its last layer fitted to the training wiggles."""
    w = make_windows(TRAIN, 3, 3, smooth=False)
    phi = NET.phi(w.S)
    theta = np.linalg.lstsq(phi, w.X, rcond=None)[0]  # (n_features, 9)
    return MLPFeatureMap(list(NET.hidden), (theta[:-1], theta[-1]), NET.activation)


def _msee(res: object) -> float:
    e = res.errors  # type: ignore[attr-defined]
    return float(np.mean(e[len(e) // 2 :] ** 2))


def test_mekf_and_adam_learn_an_offset_the_network_never_saw() -> None:
    net = _fitted_net()
    P = wiggle(7, T=200) + np.array([0.05, -0.03, 0.02])
    static = _msee(StaticNetworkPredictor(net).fit(TRAIN).run_trial(P, 1))
    mekf = _msee(MEKFPredictor(net, adapt=2, gain=100.0).fit(TRAIN).run_trial(P, 1))
    adam = _msee(OnlineGradientPredictor(net, "adam", lr=1e-2).fit(TRAIN).run_trial(P, 1))
    assert mekf < 0.5 * static
    assert adam < 0.5 * static


def test_the_gradient_guard_restarts_a_diverging_sgd() -> None:
    P = wiggle(3, T=200)
    pred = OnlineGradientPredictor(NET, "sgd", lr=1e4).fit(TRAIN)
    res = pred.run_trial(P, 1)
    static = StaticNetworkPredictor(NET).fit(TRAIN).run_trial(P, 1)
    assert pred.n_rejected + pred.n_resets > 0
    assert np.isfinite(res.means).all()
    assert float(np.mean(res.errors**2)) < 100 * float(np.mean(static.errors**2))


def test_bad_settings_raise_clearly() -> None:
    with pytest.raises(ValueError, match="optimizer"):
        OnlineGradientPredictor(NET, "rmsprop")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="lr"):
        OnlineGradientPredictor(NET, "sgd", lr=0.0)
    with pytest.raises(ValueError, match="gain"):
        MEKFPredictor(NET, gain=-1.0)
    with pytest.raises(ValueError, match="reset"):
        MEKFPredictor(NET, reset="never")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fit"):
        MEKFPredictor(NET).run_trial(wiggle(1), 1)
