"""How sure a table's numbers are: bootstrap intervals over trials, paired comparisons.

A cell of the tables pools the squared errors of all scored steps of all held-out
trials. Its 95 % interval comes from resampling whole trials (a trial's steps are not
independent), B times, and pooling again: :func:`bootstrap_intervals`, for the MSEE and
for the coverage of the 95 % ellipsoids (the share of targets inside, pooled the same
way: with a test set of ten short trials a coverage of 0.92 may not differ from 0.95).
The resamples of one data set are the same for every method, so a paired comparison of
two methods (:func:`paired_comparisons`) reads the distribution of the difference of
their pooled MSEE over the same resamples: "beats" means the difference's upper bound
is below 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..predictors import TrialResult
from .metrics import block_stats

__all__ = ["bootstrap_intervals", "paired_comparisons", "trial_sums"]

GROUP = ["seed", "dataset", "method", "protocol", "horizon"]


def trial_sums(
    results: Sequence[TrialResult], trial_ids: Sequence[str], horizon: int | None = None
) -> list[dict[str, Any]]:
    """Per trial and lead time (and "all"): the sum and count of squared errors (cm^2),
    and how many targets were inside their 95 % ellipsoid (``in_sum``) of how many
    (``in_count``; the coverage of :mod:`~nnrls.evaluation.metrics`).

    The lead times are the results' own (``TrialResult.leads``; `horizon` is not used
    and kept for old callers). Missing target frames are left out, as in the metrics.
    """
    rows = []
    for res, tid in zip(results, trial_ids, strict=True):
        if len(res) == 0:
            continue
        sq = (res.errors * 100.0) ** 2
        inside = []
        for i in range(len(res.leads)):  # the targets of lead i that exist, inside or not
            ok = np.isfinite(sq[:, 3 * i : 3 * i + 3]).all(axis=1)
            st = block_stats(res.errors[ok], res.covs[ok], i + 1)
            inside.append(st["inside"])
        blocks: list[tuple[int | str, int]] = [(h, i) for i, h in enumerate(res.leads)]
        for h, i in [*blocks, ("all", -1)]:
            block = sq if h == "all" else sq[:, 3 * i : 3 * i + 3]
            ok = np.isfinite(block)
            hit = np.concatenate(inside) if h == "all" else inside[i]
            rows.append(
                {
                    "trial": tid,
                    "horizon": str(h),
                    "sq_sum": float(np.sum(block[ok])),
                    "count": int(np.sum(ok)),
                    "in_sum": int(np.sum(hit)),
                    "in_count": int(hit.size),
                }
            )
    return rows


def _resamples(n: int, B: int, key: Sequence[int]) -> np.ndarray:
    """(B, n) counts of each trial in B bootstrap resamples, seeded by `key`."""
    rng = np.random.default_rng(list(key))
    idx = rng.integers(0, n, size=(B, n))
    counts = np.zeros((B, n))
    np.add.at(counts, (np.arange(B)[:, None], idx), 1.0)
    return counts


def _key(seed: int, dataset: str) -> list[int]:
    return [int(seed), *dataset.encode()]


def _pooled(
    group: pd.DataFrame,
    trials: list[str],
    B: int,
    key: list[int],
    cols: tuple[str, str] = ("sq_sum", "count"),
) -> np.ndarray:
    """The pooled ratio ``sum(cols[0]) / sum(cols[1])`` in B resamples of `trials` (a
    trial not in `group`, one without a forecast of this method, adds nothing)."""
    g = group.set_index("trial")[list(cols)].reindex(trials, fill_value=0)  # sums only
    counts = _resamples(len(trials), B, key)
    num = counts @ g[cols[0]].to_numpy(float)
    den = counts @ g[cols[1]].to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        out: np.ndarray = num / den
    return out


def bootstrap_intervals(per_trial: pd.DataFrame, B: int = 1000) -> pd.DataFrame:
    """95 % bootstrap intervals of the MSEE (cm^2) and of the coverage of the 95 %
    ellipsoids of every cell, resampling trials (the same resamples for both)."""
    cols = [*GROUP, "metric", "value", "lo", "hi", "trials"]
    if per_trial.empty:
        return pd.DataFrame(columns=cols)
    rows = []
    for keys, g in per_trial.groupby(GROUP, sort=False):
        seed, dataset = int(str(keys[0])), str(keys[1])
        trials = sorted(
            per_trial[(per_trial.seed == seed) & (per_trial.dataset == dataset)].trial.unique()
        )
        boot = _pooled(g, trials, B, _key(seed, dataset))
        value = float(g.sq_sum.sum() / g["count"].sum())
        lo, hi = np.nanpercentile(boot, [2.5, 97.5])
        rows.append([*keys, "msee_cm2", value, float(lo), float(hi), len(g)])
        if "in_sum" in g and g["in_count"].sum() > 0:
            boot = _pooled(g, trials, B, _key(seed, dataset), ("in_sum", "in_count"))
            value = float(g.in_sum.sum() / g["in_count"].sum())
            lo, hi = np.nanpercentile(boot, [2.5, 97.5])
            rows.append([*keys, "coverage95", value, float(lo), float(hi), len(g)])
    return pd.DataFrame(rows, columns=cols)


def paired_comparisons(
    per_trial: pd.DataFrame,
    candidates: Sequence[str],
    baselines: Sequence[str],
    B: int = 1000,
    protocol: str = "causal",
) -> pd.DataFrame:
    """Each candidate against the best baseline (lowest MSEE) of each data set and horizon.

    Returns ``seed, dataset, horizon, method, baseline, msee, baseline_msee, diff, lo, hi,
    p_better`` with the 95 % bootstrap interval of ``msee - baseline_msee`` over the same
    trial resamples and the share of resamples in which the candidate is lower.
    """
    cols = ["seed", "dataset", "horizon", "method", "baseline", "msee", "baseline_msee",
            "diff", "lo", "hi", "p_better"]  # fmt: skip
    pt = per_trial[per_trial.protocol == protocol] if not per_trial.empty else per_trial
    rows = []
    if pt.empty:
        return pd.DataFrame(columns=cols)
    for (seed, dataset, horizon), g in pt.groupby(["seed", "dataset", "horizon"], sort=False):
        trials = sorted(g.trial.unique())
        key = _key(int(str(seed)), str(dataset))
        point = g.groupby("method").apply(
            lambda x: x.sq_sum.sum() / x["count"].sum(), include_groups=False
        )
        base = [b for b in baselines if b in point.index]
        if not base:
            continue
        best = min(base, key=lambda b: point[b])
        ref = _pooled(g[g.method == best], trials, B, key)
        for cand in candidates:
            if cand not in point.index:
                continue
            diff = _pooled(g[g.method == cand], trials, B, key) - ref
            lo, hi = np.nanpercentile(diff, [2.5, 97.5])
            rows.append([seed, dataset, horizon, cand, best, float(point[cand]),
                         float(point[best]), float(point[cand] - point[best]), float(lo),
                         float(hi), float(np.nanmean(diff < 0))])  # fmt: skip
    return pd.DataFrame(rows, columns=cols)
