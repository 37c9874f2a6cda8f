"""Bootstrap intervals over trials: the coverage's against the metrics and a literal loop."""

from __future__ import annotations

import numpy as np
import pandas as pd

from nnrls.evaluation.metrics import score_trials
from nnrls.evaluation.stats import bootstrap_intervals, trial_sums
from nnrls.predictors import ConstantVelocityPredictor, TrialResult


def _runs(n: int = 8) -> tuple[list[TrialResult], list[str]]:
    g = np.random.default_rng(3)
    pred = ConstantVelocityPredictor(horizon=2, cov=4e-5)  # too small for some trials
    trials = [np.cumsum(g.normal(0, 0.002 * (1 + i % 3), (60 + 7 * i, 3)), axis=0)
              for i in range(n)]  # fmt: skip
    trials[2][10] = np.nan  # a missing frame: its targets are left out
    return [pred.run_trial(P, label=1) for P in trials], [f"t{i}" for i in range(n)]


def _table(results: list[TrialResult], ids: list[str]) -> pd.DataFrame:
    tag = {"seed": 0, "dataset": "walk", "method": "cv", "protocol": "causal"}
    return pd.DataFrame([{**tag, **r} for r in trial_sums(results, ids)])


def test_the_trial_sums_pool_to_the_coverage_of_the_metrics() -> None:
    results, ids = _runs()
    pt = _table(results, ids)
    want = {(r["horizon"], r["metric"]): r["value"] for r in score_trials(results)
            if r["axis"] == "all"}  # fmt: skip
    for h, g in pt.groupby("horizon"):
        key = int(str(h)) if h != "all" else "all"
        assert g.in_sum.sum() / g.in_count.sum() == want[(key, "coverage95")]
        assert np.isclose(g.sq_sum.sum() / g["count"].sum(), want[(key, "msee_cm2")], rtol=1e-12)


def test_the_coverage_interval_is_a_bootstrap_over_whole_trials() -> None:
    results, ids = _runs()
    pt = _table(results, ids)
    B = 200
    iv = bootstrap_intervals(pt, B=B)
    got = iv[(iv.metric == "coverage95") & (iv.horizon == "2")].iloc[0]
    cell = pt[pt.horizon == "2"].set_index("trial").loc[sorted(ids)]
    rng = np.random.default_rng([0, *b"walk"])  # the resamples of data set "walk", seed 0
    draws = rng.integers(0, len(ids), size=(B, len(ids)))
    boot = [cell.in_sum.iloc[d].sum() / cell.in_count.iloc[d].sum() for d in draws]
    lo, hi = np.percentile(boot, [2.5, 97.5])
    assert (got.lo, got.hi) == (lo, hi)
    assert got.value == cell.in_sum.sum() / cell.in_count.sum()
    assert got.lo < got.value < got.hi < 1.0  # the trials differ: a real interval
    assert got.trials == len(ids)
    assert set(iv.metric) == {"msee_cm2", "coverage95"}


def test_a_trial_without_a_forecast_of_one_method_adds_nothing_to_its_resamples() -> None:
    results, ids = _runs(12)  # t10 sorts before t2: the table is not in sorted order
    pt = _table(results, ids)
    other = pt[pt.trial != "t3"].assign(method="cv2")  # cv2 made no forecast in trial t3
    both = pd.concat([pt, other], ignore_index=True)
    assert pd.api.types.is_string_dtype(both.method)  # text columns, as a run's table has
    iv = bootstrap_intervals(both, B=100)
    for metric in ("msee_cm2", "coverage95"):
        got = iv[(iv.method == "cv2") & (iv.metric == metric) & (iv.horizon == "all")]
        assert len(got) == 1 and got.trials.iloc[0] == len(ids) - 1
        assert np.isfinite(got[["value", "lo", "hi"]].to_numpy(float)).all()
        full = iv[(iv.method == "cv") & (iv.metric == metric) & (iv.horizon == "all")]
        assert full.trials.iloc[0] == len(ids)
