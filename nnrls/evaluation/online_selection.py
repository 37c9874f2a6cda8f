"""Honest settings for the rows that adapt more than the last layer (MEKF, SGD, Adam).

Chosen as the recommended methods' settings are (:mod:`.selection`): on the training
trials only, by folds of whole trials, each fold's paper-configuration network trained
on the fold's other trials; the setting with the lowest mean held-out MSEE wins. To
bound the cost, each fold's held-out run stops after :data:`MAX_FRAMES` frames (whole
trials, in order); every method is adapted from the offline network at each trial.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..data import TrajectorySet
from ..features import MLPFeatureMap
from ..filters.errors import FilterDivergenceError
from ..predictors import Predictor, TrialResult
from ..predictors.online_nn import MEKFPredictor, OnlineGradientPredictor

__all__ = ["MAX_FRAMES", "ONLINE_GRID", "QUICK_ONLINE_GRID", "online_predictor", "select_online"]

#: The settings tried: MEKF's gain and forgetting, SGD's relative and Adam's learning rate.
_MEKF = tuple({"gain": g, "lam": lam} for g in (0.1, 1.0, 10.0) for lam in (0.99, 0.998))
ONLINE_GRID: dict[str, tuple[dict[str, float], ...]] = {
    "mekf": _MEKF,  # the last two layers
    "mekf-last": _MEKF,  # the last layer only: what the second layer adds
    "sgd": tuple({"lr": lr} for lr in (0.001, 0.01, 0.1)),
    "adam": tuple({"lr": lr} for lr in (1e-5, 1e-4, 1e-3)),
}
#: The settings of ``--quick`` runs.
QUICK_ONLINE_GRID: dict[str, tuple[dict[str, float], ...]] = {
    "mekf": ({"gain": 0.1, "lam": 0.998},),
    "mekf-last": ({"gain": 0.1, "lam": 0.998},),
    "sgd": ({"lr": 0.01},),
    "adam": ({"lr": 1e-5},),
}
#: The revision of the rows' own safeguards (in the selection's cache key).
GUARD = 3
#: Held-out frames per fold (``--quick``: a fifth).
MAX_FRAMES = 1000
#: The layers the rows adapt (from the last).
LAYERS = 2


def online_predictor(
    kind: str, net: MLPFeatureMap, params: dict[str, float], train: Any, adapt: int | str = LAYERS
) -> Predictor:
    """A fitted MEKF (``kind`` "mekf" or "mekf-last") or online SGD / Adam predictor."""
    if kind in ("mekf", "mekf-last"):
        return MEKFPredictor(net, adapt=adapt, gain=params["gain"], lam=params["lam"]).fit(train)
    if kind in ("sgd", "adam"):
        return OnlineGradientPredictor(net, kind, lr=params["lr"], adapt=adapt).fit(train)  # type: ignore[arg-type]
    raise ValueError(f"kind must be 'mekf', 'mekf-last', 'sgd' or 'adam', got {kind!r}")


def _capped(trials: TrajectorySet, frames: int) -> TrajectorySet:
    out, n = [], 0
    for tr in trials:
        if n >= frames:
            break
        out.append(tr)
        n += len(tr)
    return TrajectorySet(out, trials.name)


def _score(pred: Predictor, trials: TrajectorySet) -> float:
    try:
        res: list[TrialResult] = [pred.run_trial(tr.positions, tr.label) for tr in trials]
    except FilterDivergenceError:
        return float("inf")
    sq = [(r.errors[r.valid] if r.valid is not None else r.errors) ** 2 for r in res if len(r)]
    with np.errstate(over="ignore", invalid="ignore"):
        value = float(1e4 * np.mean(np.concatenate(sq))) if sq else float("inf")
    return value if np.isfinite(value) else float("inf")


def select_online(
    dataset: str,
    train: TrajectorySet,
    fold_nets: dict[int, MLPFeatureMap],
    folds: Sequence[tuple[list[int], list[int]]],
    quick: bool = False,
) -> tuple[dict[str, dict[str, float]], list[dict[str, Any]]]:
    """``(choices, rows)``: the setting chosen for each kind, and every score."""
    grid = QUICK_ONLINE_GRID if quick else ONLINE_GRID
    cap = MAX_FRAMES // 5 if quick else MAX_FRAMES
    rows: list[dict[str, Any]] = []
    choices: dict[str, dict[str, float]] = {}
    for kind, settings in grid.items():
        scores = {i: [] for i in range(len(settings))}  # type: dict[int, list[float]]
        for f, (fit_idx, held_idx) in enumerate(folds):
            fit = TrajectorySet([train[i] for i in fit_idx], train.name)
            held = _capped(TrajectorySet([train[i] for i in held_idx], train.name), cap)
            for i, params in enumerate(settings):
                layers = 1 if kind == "mekf-last" else LAYERS
                value = _score(online_predictor(kind, fold_nets[f], params, fit, layers), held)
                scores[i].append(value)
                label = " ".join(f"{k}={v:g}" for k, v in params.items())
                rows.append({"dataset": dataset, "candidate": f"{kind} {label}", "fold": f,
                             "metric": "msee_cm2", "value": value, "chosen": False})  # fmt: skip
        best = min(scores, key=lambda i: (float(np.mean(scores[i])), i))
        choices[kind] = dict(settings[best])
        chosen = f"{kind} " + " ".join(f"{k}={v:g}" for k, v in settings[best].items())
        for r in rows:
            if r["candidate"] == chosen:
                r["chosen"] = True
    return choices, rows
