"""Online aggregation of experts per lead time (BOA, ML-Poly): regret, weights, protocol."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest

from nnrls.predictors import (
    AggregatePredictor,
    ConstantVelocityPredictor,
    KalmanPredictor,
    Predictor,
    Protocol,
)
from nnrls.predictors.aggregation import Method
from tests.predictors.test_predictors import FACTORIES, wiggle


class Scripted(Predictor):
    """An expert that knows the path and adds a scripted error: at time k its lead-l
    forecast is ``truth[k + leads[l]] + errors[k, l]`` (leads as given, e.g. sparse)."""

    imputes = False

    def __init__(
        self, truth: np.ndarray, errors: np.ndarray, leads: tuple[int, ...], cov: float = 1e-4
    ) -> None:
        super().__init__(1, tuple(leads))
        self.truth, self.errors, self._leads = truth, errors, tuple(leads)
        self.cov = cov * np.eye(3 * len(leads))
        self.name = "scripted"

    def _forecast(self) -> tuple[np.ndarray, np.ndarray]:
        idx = np.minimum(self.k + np.array(self._leads), len(self.truth) - 1)
        return (self.truth[idx] + self.errors[self.k]).ravel(), self.cov.copy()


def path(T: int, seed: int = 0) -> np.ndarray:
    g = np.random.default_rng(seed)
    v = np.cumsum(g.normal(0, 1e-3, (T, 3)), axis=0)
    return np.cumsum(v, axis=0) * 0.1


def switching(T: int, leads: tuple[int, ...], seed: int = 0) -> tuple[np.ndarray, list[Scripted]]:
    """Three experts: 0 is best in the first half, 1 in the second, 2 is fair throughout."""
    g = np.random.default_rng(seed + 1)
    P, L = path(T, seed), len(leads)
    half = np.arange(T)[:, None, None] < T // 2
    sd = [np.where(half, 0.01, 0.05), np.where(half, 0.05, 0.01), np.full((T, 1, 1), 0.04)]
    experts = [Scripted(P, s * g.normal(size=(T, L, 3)), leads) for s in sd]
    return P, experts


def run(agg: Predictor, P: np.ndarray) -> None:  # observe a whole trial
    agg.start(1)
    for p in P:
        agg.observe(p)


def forecasts(P: np.ndarray, leads: tuple[int, ...], pred: Predictor) -> np.ndarray:
    """The lead-l forecasts of p(k) (T, L, 3), made at k - leads[l] (NaN before)."""
    T, L = len(P), len(leads)
    out = np.full((T, L, 3), np.nan)
    pred.start(1)
    for k in range(T):
        pred.observe(P[k])
        mean = pred.forecast()[0].reshape(L, 3)
        for j, h in enumerate(leads):
            if k + h < T:
                out[k + h, j] = mean[j]
    return out


def scripted_forecasts(e: Scripted) -> np.ndarray:
    """:func:`forecasts` of a scripted expert, vectorised: truth plus its error."""
    T, L = e.errors.shape[:2]
    out = np.full((T, L, 3), np.nan)
    for j, h in enumerate(e.leads):
        out[h:, j] = e.truth[h:] + e.errors[: T - h, j]
    return out


def second_order(P: np.ndarray, agg: np.ndarray, experts: np.ndarray) -> tuple[np.ndarray, ...]:
    """Linearized regrets r (K, T, L) of forecasts `agg` (T, L, 3) against `experts`
    (K, T, L, 3), from the forecasts alone: r = g . (y - y_i), g = 2 (y - p); returns the
    sums R, V = sum r^2 and E = max |r|, each (K, L)."""
    g = 2.0 * (agg - P[:, None, :])
    r = np.nan_to_num(np.einsum("tld,ktld->ktl", g, agg[None] - experts))
    return r.sum(axis=1), (r * r).sum(axis=1), np.abs(r).max(axis=1)


def oracle_bound(V: np.ndarray, E: np.ndarray, K: int) -> np.ndarray:
    """Twice the second-order bound of exponential weights with the best fixed rate
    eta <= 1/(2E) in hindsight, 2 sqrt(V log K) + 4 E log K (the factor 2 is our allowance
    for an adaptive rate; not a constant from the papers)."""
    out: np.ndarray = 2.0 * (2.0 * np.sqrt(V * np.log(K)) + 4.0 * E * np.log(K))
    return out


@pytest.mark.parametrize("method", ["boa", "ml-poly"])
def test_regret_bound_on_a_switching_sequence(method: Method) -> None:
    """Expert 0 is best in the first half, expert 1 in the second, expert 2 fair."""
    leads = (1, 4)
    excess, per_round = [], []
    for T in (500, 2000, 8000):
        P, experts = switching(T, leads)
        agg = AggregatePredictor(experts, method=method)
        ya = forecasts(P, leads, agg)
        ye = np.array([scripted_forecasts(e) for e in experts])
        np.testing.assert_allclose(ye[0], forecasts(P, leads, experts[0]), rtol=1e-12)
        la = np.nansum(np.sum((ya - P[:, None]) ** 2, axis=-1), axis=0)  # (L,)
        le = np.nansum(np.sum((ye - P[None, :, None]) ** 2, axis=-1), axis=1)  # (K, L)
        # the class's own report agrees with the losses recomputed from the forecasts
        rep = agg.regret()
        np.testing.assert_allclose(rep.regret, la[None, :] - le, rtol=1e-9)
        R, V, E = second_order(P, ya, ye)
        np.testing.assert_allclose(rep.linearized, R, rtol=1e-8, atol=1e-12)
        assert (rep.regret <= rep.linearized + 1e-12).all()  # convexity
        bound = oracle_bound(V, E, len(experts))
        assert (bound >= R).all(), (R, bound)
        # hence the aggregate's loss is at most the best expert's plus the bound
        assert (la <= le.min(axis=0) + bound.min(axis=0)).all()
        excess.append((la - le.min(axis=0)) / T)
        per_round.append(R.max(axis=0) / T)
    # the regret per round against the best fixed expert vanishes (here it is negative:
    # the linearized loss competes with the best convex combination)
    assert (np.array(excess) < 0).all()
    # and the largest linearized regret per round falls (16 times the rounds: at least 2x)
    assert (per_round[2] < 0.5 * per_round[0]).all(), per_round


def test_an_equal_weight_average_breaks_the_bound() -> None:
    """The same check on a forecaster that does not learn fails: the test can fail."""
    leads = (1,)
    P, experts = switching(8000, leads)
    ye = np.array([scripted_forecasts(e) for e in experts])
    R, V, E = second_order(P, ye.mean(axis=0), ye)
    assert (oracle_bound(V, E, len(experts)) < R).any()


def test_one_expert_is_that_expert() -> None:
    P = wiggle(2, T=50)
    kf = KalmanPredictor("cv", q=1e-5, r=1e-5)
    for method in ("boa", "ml-poly"):
        a = AggregatePredictor([kf], method=method).run_trial(P, 1)
        b = kf.run_trial(P, 1)
        np.testing.assert_allclose(a.means, b.means, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.covs, b.covs, rtol=1e-10, atol=1e-15)


def test_weights_are_per_lead_with_sparse_leads() -> None:
    """Expert 0 is exact at lead 2 and off at lead 5, expert 1 the opposite."""
    leads = (2, 5)
    T = 300
    P = path(T, 3)
    g = np.random.default_rng(4)
    e0 = np.zeros((T, 2, 3))
    e0[:, 1] = 0.05 * g.normal(size=(T, 3))
    e1 = np.zeros((T, 2, 3))
    e1[:, 0] = 0.05 * g.normal(size=(T, 3))
    for method in ("boa", "ml-poly"):
        agg = AggregatePredictor([Scripted(P, e0, leads), Scripted(P, e1, leads)], method=method)
        assert agg.leads == leads and agg.n_leads == 2
        run(agg, P)
        w = agg.weights
        assert w.shape == (2, 2)
        assert w[0, 0] > 0.95 and w[1, 1] > 0.95, w
        # rounds: lead l is first scored at k = leads[l]
        assert (agg.regret().rounds == np.array([T - 2, T - 5])).all()
        mean, cov = agg.forecast()
        assert mean.shape == (6,) and cov.shape == (6, 6)
        assert np.linalg.eigvalsh(cov).min() > -1e-15


def test_missing_frames_skip_rounds_and_freeze_the_weights() -> None:
    leads = (1, 3)
    T = 120
    P, experts = switching(T, leads, seed=5)
    Pm = P.copy()
    gone = [40, 41, 70]
    Pm[gone] = np.nan
    agg = AggregatePredictor(experts)
    agg.start(1)
    for k in range(T):
        before = (agg._V.copy(), agg._Rreg.copy())
        agg.observe(Pm[k])
        if k in gone:  # nothing scored: the state is unchanged
            np.testing.assert_array_equal(agg._V, before[0])
            np.testing.assert_array_equal(agg._Rreg, before[1])
    # rounds: observed k whose target time k - h >= 0, every expert always awake
    want = [sum(1 for k in range(h, T) if k not in gone) for h in leads]
    assert (agg.regret().rounds == np.array(want)[None, :]).all()


def test_sleeping_experts_are_renormalised_over_the_awake() -> None:
    P = wiggle(3, T=60)
    cv = ConstantVelocityPredictor(cov=1e-4)  # ready after 2 frames
    kf = KalmanPredictor("cv", q=1e-5, r=1e-5, n_past=5)  # after 5
    agg = AggregatePredictor([cv, kf], record_weights=True)
    run(agg, P)
    times, W = agg.weight_history
    assert W.shape == (len(times), 2, 3)
    early = times < 4
    np.testing.assert_allclose(W[early, 0], 1.0)
    np.testing.assert_allclose(W[early, 1], 0.0)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)


def replayed(
    pred: Predictor, P: np.ndarray, times: np.ndarray, at: int
) -> tuple[np.ndarray, np.ndarray]:
    """The forecasts at `times` of an explicit observe/forecast loop, with the predictor
    pickled and restored after frame `at`."""
    pred.start(1)
    means, covs = [], []
    for k, p in enumerate(P):
        pred.observe(p)
        if k == at:
            pred = pickle.loads(pickle.dumps(pred))
        if k in times:
            m, C = pred.forecast()
            means.append(m)
            covs.append(C)
    return np.array(means), np.array(covs)


def test_run_trial_equals_the_loop_and_pickles() -> None:
    P = wiggle(4, T=60)
    Pm = P.copy()
    Pm[30] = np.nan
    experts = [ConstantVelocityPredictor(cov=1e-4), KalmanPredictor("ca", q=1e-4, r=1e-5)]
    for method in ("boa", "ml-poly"):
        agg = AggregatePredictor(experts, method=method)
        res = agg.run_trial(Pm, 1)
        means, covs = replayed(AggregatePredictor(experts, method=method), Pm, res.times, 25)
        np.testing.assert_allclose(res.means, means, rtol=1e-12)
        np.testing.assert_allclose(res.covs, covs, rtol=1e-12)


def test_reset_keep_carries_the_weights_over() -> None:
    leads = (1,)
    P, experts = switching(200, leads, seed=6)
    keep = AggregatePredictor(experts, reset="keep")
    fresh = AggregatePredictor(experts)
    run(keep, P)
    run(fresh, P)
    keep.start(1)
    fresh.start(1)
    keep.observe(P[0])
    fresh.observe(P[0])
    np.testing.assert_allclose(fresh.weights, 1.0 / 3)
    assert not np.allclose(keep.weights, 1.0 / 3)


@pytest.mark.parametrize("loss", ["linearized", "squared"])
def test_reset_label_keeps_each_labels_weights(loss: str) -> None:
    """Expert 0 is best on label 1's trials, expert 1 on label 2's: per-label weights
    start each trial from its label's, an unseen label from the prior; "keep" carries
    one state over whatever the label."""
    T, g = 300, np.random.default_rng(3)
    P = path(T, 3)
    noise = g.normal(size=(T, 1, 3))
    sd = {1: (0.01, 0.05, 0.04), 2: (0.05, 0.01, 0.04)}
    experts = [Scripted(P, 0.0 * noise, (1,)) for _ in range(3)]
    by_label = AggregatePredictor(experts, reset="label", loss=loss)  # type: ignore[arg-type]
    keep = AggregatePredictor(experts, reset="keep", loss=loss)  # type: ignore[arg-type]

    def trial(agg: AggregatePredictor, label: int) -> None:
        for e, s in zip(agg.experts, sd[label], strict=True):
            e.errors = s * noise  # type: ignore[attr-defined]
        agg.start(label)
        for p in P:
            agg.observe(p)

    for agg in (by_label, keep):
        trial(agg, 1)
        trial(agg, 2)

    def first_weights(agg: AggregatePredictor, label: int) -> np.ndarray:
        agg.start(label)
        agg.observe(P[0])
        return agg.weights[:, 0]

    assert np.argmax(first_weights(by_label, 1)) == 0
    assert np.argmax(first_weights(by_label, 2)) == 1
    np.testing.assert_allclose(first_weights(by_label, 3), 1.0 / 3)
    k1 = first_weights(keep, 1)  # "keep": one state for every label
    np.testing.assert_allclose(first_weights(keep, 2), k1)
    np.testing.assert_allclose(first_weights(keep, 3), k1)
    back = pickle.loads(pickle.dumps(by_label))
    np.testing.assert_allclose(first_weights(back, 2), first_weights(by_label, 2))


def test_the_squared_loss_follows_the_exact_regret() -> None:
    P, experts = switching(200, (1,), seed=4)
    agg = AggregatePredictor(experts, loss="squared")
    run(agg, P)
    rep = agg.regret()
    assert (rep.linearized >= rep.regret - 1e-12).all()  # the linearized bounds the exact
    lin = AggregatePredictor(experts)
    run(lin, P)
    np.testing.assert_allclose(lin.regret().linearized, lin._R)
    np.testing.assert_allclose(rep.regret, agg._R, rtol=1e-10)  # the weights follow it


@pytest.mark.parametrize(
    ("kwargs", "err", "match"),
    [
        ({"experts": []}, TypeError, "experts"),
        ({"experts": "cv"}, TypeError, "experts"),
        ({"method": "ewa"}, ValueError, "method"),
        ({"reset": "never"}, ValueError, "reset"),
        ({"loss": "abs"}, ValueError, "loss"),
        ({"prior": [1.0]}, ValueError, "prior"),
        ({"prior": [1.0, -1.0]}, ValueError, "prior"),
        ({"prior": ["a", "b"]}, TypeError, "prior"),
        ({"record_weights": 1}, TypeError, "record_weights"),
        ({"name": 3}, TypeError, "name"),
    ],
)
def test_bad_options_are_refused(kwargs: dict[str, Any], err: type, match: str) -> None:
    args: dict[str, Any] = {
        "experts": [ConstantVelocityPredictor(cov=1e-4), KalmanPredictor("cv")]
    }
    args.update(kwargs)
    experts = args.pop("experts")
    with pytest.raises(err, match=match):
        AggregatePredictor(experts, **args)


def test_experts_with_other_leads_are_refused() -> None:
    with pytest.raises(ValueError, match="share the leads"):
        AggregatePredictor(
            [ConstantVelocityPredictor(cov=1e-4), ConstantVelocityPredictor(horizon=2, cov=1e-4)]
        )


@pytest.mark.parametrize("protocol", ["causal", "apriori", "aposteriori"])
def test_adaptive_experts_under_every_protocol(protocol: Protocol) -> None:
    """The network (adapting), the network without adaptation and a Kalman filter with a
    shorter window: the aggregate forwards adapt, scores what it issued, stays finite."""
    experts = [FACTORIES[n]() for n in ("rls-joint", "nn-static", "kalman-cv")]
    P = wiggle(7, T=60)
    agg = AggregatePredictor(experts)
    res = agg.run_trial(P, 1, protocol)
    assert np.isfinite(res.means).all() and np.isfinite(res.covs).all()
    assert (agg.regret().rounds > 0).all()
    if protocol == "causal":  # the network alone under the same protocol differs
        alone = experts[0].run_trial(P, 1, protocol)
        assert not np.allclose(alone.means, res.means)
