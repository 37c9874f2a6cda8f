"""Adaptive conformal inference of the ellipsoids per lead: coverage on a drifting stream."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
from scipy.stats import chi2

from nnrls.predictors import (
    AggregatePredictor,
    ConformalCalibrator,
    ConformalPredictor,
    ConstantVelocityPredictor,
    KalmanPredictor,
    Predictor,
)
from tests.predictors.test_aggregation import Scripted, path, replayed
from tests.predictors.test_predictors import wiggle

LEADS = (2, 5)


def drifting(T: int, seed: int = 0) -> tuple[np.ndarray, Scripted]:
    """Positions whose noise variance grows 4x over the stream, and a base predictor that
    knows the clean path but forecasts with the first variance throughout."""
    g = np.random.default_rng(seed)
    clean = path(T, seed)
    sd = 0.01 * np.sqrt(1.0 + 3.0 * np.arange(T) / T)  # variance 1x -> 4x
    P = clean + sd[:, None] * g.normal(size=(T, 3))
    base = Scripted(clean, np.zeros((T, len(LEADS), 3)), LEADS, cov=1e-4)
    return P, base


def issued(pred: Predictor, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every forecast the predictor issues: means (T, L, 3) and blocks (T, L, 3, 3)."""
    T, L = len(P), pred.n_leads
    means, blocks = np.full((T, L, 3), np.nan), np.full((T, L, 3, 3), np.nan)
    pred.start(1)
    for k in range(T):
        pred.observe(P[k])
        if pred.ready:
            m, C = pred.forecast()
            means[k] = m.reshape(L, 3)
            C4 = C.reshape(L, 3, L, 3)
            blocks[k] = C4[np.arange(L), :, np.arange(L), :]
    return means, blocks


def inside(
    P: np.ndarray, leads: tuple[int, ...], means: np.ndarray, blocks: np.ndarray, level: float
) -> list[np.ndarray]:
    """Per lead, whether each target p(k + h) fell in the `level` ellipsoid issued at k
    (scipy's chi-square quantile: an independent reference)."""
    q = chi2.ppf(level, 3)
    out = []
    for j, h in enumerate(leads):
        e = P[h:] - means[: len(P) - h, j]
        C = blocks[: len(P) - h, j]
        keep = np.isfinite(e).all(axis=1) & np.isfinite(C).all(axis=(1, 2))
        d2 = np.einsum("ti,ti->t", e[keep], np.linalg.solve(C[keep], e[keep][..., None])[..., 0])
        out.append(d2 <= q)
    return out


@pytest.mark.parametrize(("level", "T"), [(0.95, 20000), (0.8, 8000)])
def test_long_run_coverage_on_a_drifting_stream(level: float, T: int) -> None:
    P, base = drifting(T)
    gamma = 0.005
    cp = ConformalPredictor(base, level=level, gamma=gamma)
    hit = inside(P, LEADS, *issued(cp, P), level)
    raw = inside(P, LEADS, *issued(base, P), level)
    cal = cp.calibrator
    for j in range(len(LEADS)):
        cover = hit[j].mean()
        n = hit[j].size
        # Gibbs and Candes, Proposition 4.1, with the extremes alpha took here
        a1 = 1.0 - level
        assert -gamma <= cal.alpha_min[j] and cal.alpha_max[j] <= 1.0 + gamma
        assert abs(cover - level) <= (max(a1, 1.0 - a1) + gamma) / (gamma * n)
        assert abs(cover - level) <= 0.01 if level == 0.95 else abs(cover - level) <= 0.02
        # the wrapper's own count is the external one
        assert cal.n_scored[j] == n and cal.n_miss[j] == n - hit[j].sum()
        # without the wrapper the fixed covariance under-covers badly
        assert raw[j].mean() < level - 0.2, raw[j].mean()
    # the scale follows the drift: about 4x the variance at the end (chi2 scaled)
    assert (cp.scales > 2.5).all() and (cp.scales < 6.0).all(), cp.scales


def test_covariance_is_a_congruence_per_lead() -> None:
    P = wiggle(1, T=80)
    kf = KalmanPredictor("cv", q=1e-5, r=1e-6, horizon=3)
    cp = ConformalPredictor(kf, warm_start=[4.0, 1.0, 0.25])
    cp.start(1)
    for p in P[:10]:
        cp.observe(p)
    mean, cov = cp.forecast()
    m0, c0 = cp.base.forecast()
    r = np.repeat(np.sqrt([4.0, 1.0, 0.25]), 3)
    np.testing.assert_array_equal(mean, m0)
    np.testing.assert_allclose(cov, c0 * r[:, None] * r[None, :], rtol=1e-12)
    assert np.linalg.eigvalsh(cov).min() > -1e-15


def test_wraps_an_aggregate_with_sparse_leads_and_missing_frames() -> None:
    T = 3000
    P, base = drifting(T, seed=2)
    g = np.random.default_rng(3)
    other = Scripted(base.truth, 0.02 * g.normal(size=(T, 2, 3)), LEADS, cov=1e-4)
    agg = AggregatePredictor([base, other])
    Pm = P.copy()
    Pm[g.random(T) < 0.05] = np.nan
    cp = ConformalPredictor(agg, level=0.9, gamma=0.01)
    assert cp.leads == LEADS and cp.name == "aggregate+aci"
    hit = inside(Pm, LEADS, *issued(cp, Pm), 0.9)
    for j in range(2):
        n = hit[j].size
        assert cp.calibrator.n_scored[j] == n
        assert abs(hit[j].mean() - 0.9) <= (0.9 + 0.01) / (0.01 * n)


def test_state_persists_across_trials_by_default() -> None:
    P, base = drifting(600, seed=4)
    keep = ConformalPredictor(base, gamma=0.02)
    fresh = ConformalPredictor(base, gamma=0.02, reset="trial")
    for cp in (keep, fresh):
        cp.run_trial(P, 1)
        cp.start(1)
    assert keep.calibrator.n_scored.sum() > 0
    assert fresh.calibrator.n_scored.sum() == 0
    np.testing.assert_array_equal(fresh.scales, 1.0)


def test_run_trial_equals_the_loop_and_pickles() -> None:
    P = wiggle(5, T=120)
    P[50] = np.nan
    base = ConstantVelocityPredictor(cov=1e-6)
    res = ConformalPredictor(base, gamma=0.05).run_trial(P, 1)
    means, covs = replayed(ConformalPredictor(base, gamma=0.05), P, res.times, 60)
    np.testing.assert_allclose(res.means, means, rtol=1e-12)
    np.testing.assert_allclose(res.covs, covs, rtol=1e-12)


def test_a_score_beyond_the_cap_is_a_miss() -> None:
    cal = ConformalCalibrator(1, level=0.5, gamma=0.1, max_scale=10.0, window=5)
    for _ in range(10):
        cal.update([1.0], cal.scales.copy(), [True])
    cal.update([1e9], cal.scales.copy(), [True])
    assert cal.n_miss[0] >= 1
    assert cal.scales[0] <= 10.0 and cal.scales[0] >= 0.1
    with pytest.raises(ValueError, match="shape"):
        cal.update([1.0, 2.0], [1.0], [True])


def test_a_run_of_misses_widens_to_the_largest_score_not_the_cap() -> None:
    """After misses drive alpha to 0 or below, ACI would issue an infinite radius; the
    ellipsoid is the largest score seen instead (was 10^4 times the covariance: 40-55 m^2
    ellipsoids at 100 ms after an unusual trial)."""
    cal = ConformalCalibrator(1, gamma=0.02, window=200)
    for _ in range(100):
        cal.update([2.0], cal.scales.copy(), [True])
    for i in range(12):  # each score beyond every one before: a miss
        cal.update([10.0 * 1.5**i], cal.scales.copy(), [True])
    assert cal.alpha[0] <= 0.0 and cal.n_miss[0] == 12
    assert cal.scales[0] == pytest.approx(10.0 * 1.5**11 / cal.chi2)


@pytest.mark.parametrize(
    ("kwargs", "err", "match"),
    [
        ({"level": 1.0}, ValueError, "level"),
        ({"level": "high"}, TypeError, "level"),
        ({"gamma": 0.0}, ValueError, "gamma"),
        ({"window": 0}, ValueError, "window"),
        ({"window": 2.5}, TypeError, "window"),
        ({"warm_start": [1.0, 2.0]}, ValueError, "warm_start"),
        ({"warm_start": -1.0}, ValueError, "warm_start"),
        ({"warm_start": True}, TypeError, "warm_start"),
        ({"max_scale": 1.0}, ValueError, "max_scale"),
        ({"reset": "never"}, ValueError, "reset"),
        ({"name": 1}, TypeError, "name"),
    ],
)
def test_bad_options_are_refused(kwargs: dict[str, Any], err: type, match: str) -> None:
    with pytest.raises(err, match=match):
        ConformalPredictor(ConstantVelocityPredictor(cov=1e-4), **kwargs)


def test_base_must_be_a_predictor() -> None:
    with pytest.raises(TypeError, match="base"):
        ConformalPredictor("kalman")  # type: ignore[arg-type]


def test_threshold_is_the_conformal_quantile_of_the_window() -> None:
    g = np.random.default_rng(7)
    cal = ConformalCalibrator(3, level=0.9, gamma=0.02, window=50)
    seen: list[np.ndarray] = []
    for _ in range(300):
        s = g.chisquare(3, size=3) * np.array([1.0, 2.0, 5.0])
        mask = g.random(3) < 0.8
        cal.update(s, cal.scales.copy(), mask)
        seen.append(np.where(mask, s, np.nan))
    S = np.array(seen)
    for j in range(3):
        last = S[:, j][np.isfinite(S[:, j])][-50:]  # the window, rebuilt independently
        rank = int(np.ceil((1 - cal.alpha[j]) * (last.size + 1)))
        want = np.sort(last)[rank - 1] / chi2.ppf(0.9, 3) if 1 <= rank <= last.size else 1e4
        assert cal.scales[j] == pytest.approx(want, rel=1e-12)
        assert cal.n_scored[j] == np.isfinite(S[:, j]).sum()


def _stream(cal: ConformalCalibrator, T: int, seed: int) -> np.ndarray:
    """Scales after each of T rounds of scores with ties and a drift, 70 % scored."""
    g = np.random.default_rng(seed)
    out = []
    for t in range(T):
        s = g.chisquare(3, cal.n_leads) * (1 + (t % 300) / 60)
        s[::2] = np.round(s[::2], 1)  # ties in the window
        cal.update(s, cal.scales * g.uniform(0.8, 1.2, cal.n_leads), g.random(cal.n_leads) < 0.7)
        out.append(cal.scales.copy())
    return np.array(out)


@pytest.mark.parametrize("window", [40, None])
def test_the_compiled_round_equals_the_interpreted_one_and_a_literal_window(
    window: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    from nnrls.predictors import conformal, conformal_kernel

    a = ConformalCalibrator(4, level=0.9, gamma=0.05, window=window)
    sa = _stream(a, 400, 3)  # unbounded: the sorted window grows past its first 64 slots
    monkeypatch.setattr(conformal, "aci_round", conformal_kernel._aci_round)
    b = ConformalCalibrator(4, level=0.9, gamma=0.05, window=window)
    np.testing.assert_array_equal(_stream(b, 400, 3), sa)
    for cal in (a, b):
        for j in range(4):
            n = int(cal._count[j])
            assert n == min(cal.n_scored[j], window or n)
            last = np.sort(cal._sorted[j, :n])
            np.testing.assert_array_equal(cal._sorted[j, :n], last)  # kept sorted
            if window:  # the ring holds the same scores, oldest at the head
                np.testing.assert_array_equal(np.sort(cal._ring[j]), last)


def test_a_calibrator_of_the_earlier_layout_continues_as_a_fresh_one() -> None:
    from collections import deque

    a = ConformalCalibrator(3, gamma=0.05, window=30)
    _stream(a, 50, 4)
    old = copy.deepcopy(a)  # the earlier layout: a deque and a sorted list per lead
    ring = [np.roll(a._ring[j], -int(a._head[j]))[: a._count[j]] for j in range(3)]
    vars(old).update(_fifo=[deque(r.tolist()) for r in ring],
                     _sorted=[a._sorted[j, : a._count[j]].tolist() for j in range(3)])  # fmt: skip
    for name in ("_ring", "_head", "_count"):
        delattr(old, name)
    twin = copy.deepcopy(old)
    np.testing.assert_array_equal(_stream(old, 100, 5), _stream(a, 100, 5))
    assert "_fifo" not in vars(old)
    twin.reset()  # forgets the earlier layout's windows too
    fresh = ConformalCalibrator(3, gamma=0.05, window=30)
    np.testing.assert_array_equal(_stream(twin, 60, 6), _stream(fresh, 60, 6))
    assert fresh._sorted.shape == (3, 30)  # a bounded window never grows
