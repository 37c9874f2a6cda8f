"""siMLPe in the whole-body evaluation: ``simlpe`` and ``simlpe-rls``.

``simlpe`` is siMLPe (Guo et al., WACV 2023) trained offline on the training trials
(:mod:`nnrls.training_simlpe`) and run in numpy (:mod:`nnrls.predictors.simlpe`), with the
covariance of its training residuals per joint and lead time. ``simlpe-rls`` is the same
network with its last layer adapted online by RLS-PAA with the MSEE, its setting (gain,
forgetting, reset) chosen by the grouped cross-validation of :func:`~nnrls.evaluation.
body.select_body` (folds of whole styles or takes, a network per fold trained on the
fold's training trials, the setting with the lowest held-out MPJPE) over
:data:`SIMLPE_GRID`, and calibrated per lead time from the chosen setting's held-out
Mahalanobis distances.

The window N of siMLPe is :data:`SIMLPE_HISTORY` frames (a third of a second on
``bandai-body``); every whole-body method of a data set is scored on the same frames, those
with N frames of history (:func:`scoring_history`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..data.body import BodySet
from ..data.directory import TRAINING_CODE, cache_dir, code_hash
from ..data.windows import lead_frames
from ..predictors.body import BodyForecast, BodyPredictor
from ..predictors.body_conformal import BodyConformalPredictor
from ..predictors.simlpe import SiMLPePredictor, SiMLPeRLSPredictor, SiMLPeWeights, windows
from ..training_simlpe import SIMLPE_CODE, SiMLPeConfig, __version__, train_simlpe_cached
from .body import BodySelection, body_folds, cached_body_selection, choose_setting, take_of
from .methods import BACKEND
from .selection import Adaptation

__all__ = [
    "SIMLPE_CONFIG",
    "SIMLPE_GRID",
    "SIMLPE_HISTORY",
    "SIMLPE_METHODS",
    "build_simlpe_method",
    "scoring_history",
    "select_simlpe",
    "simlpe_network",
    "simlpe_stage",
]

#: The siMLPe rows.
SIMLPE_METHODS = ("simlpe", "simlpe-rls")
#: siMLPe's window N in frames per data set (1/3 s at 30 fps; 1/6 s at 120 Hz).
SIMLPE_HISTORY = {"bandai-body": 10, "cmu-body": 20}
#: The training of the evaluation's networks, and of ``--quick`` runs.
SIMLPE_CONFIG = SiMLPeConfig()
SIMLPE_QUICK = SiMLPeConfig(n_blocks=2, iterations=40, batch=32)
#: The adaptation settings of ``simlpe-rls``'s selection (static included).
SIMLPE_GRID: tuple[Adaptation, ...] = (
    Adaptation(0.0, 1.0, "trial"),
    *(Adaptation(g, lam1, "trial") for g in (0.1, 1.0, 10.0) for lam1 in (0.99, 0.998)),
    Adaptation(1.0, 0.998, "keep"),
)
QUICK_GRID: tuple[Adaptation, ...] = (
    Adaptation(0.0, 1.0, "trial"),
    Adaptation(1.0, 0.99, "trial"),
)
#: At most this many training windows per network (drawn with the seed).
MAX_WINDOWS = 30000


def scoring_history(dataset: str) -> int:
    """The frames of history every whole-body method of `dataset` is scored after."""
    return SIMLPE_HISTORY.get(dataset, 10)


def simlpe_network(trials: BodySet, seed: int, quick: bool, leads: Any) -> SiMLPeWeights:
    """siMLPe trained on the windows of `trials` (cached; see the module)."""
    lf = lead_frames(leads)
    P, Y = windows(trials, scoring_history(trials.name), lf)
    if len(P) > MAX_WINDOWS:
        keep = np.sort(np.random.default_rng(seed).choice(len(P), MAX_WINDOWS, replace=False))
        P, Y = P[keep], Y[keep]
    cfg = replace(SIMLPE_QUICK if quick else SIMLPE_CONFIG, seed=seed)
    return train_simlpe_cached(P, Y, lf, cfg, name=f"simlpe-{trials.name}")[0]


def gain_unit(weights: SiMLPeWeights, trials: BodySet) -> float:
    """1 / mean(phi^T phi) over the (subsampled) training windows."""
    P, _ = windows(trials, weights.n_past, tuple(int(h) for h in weights.leads), stride=4)
    phi, _ = weights.features(P[:: max(1, len(P) // 2000)])
    return float(1.0 / np.mean(np.sum(phi * phi, axis=2)))


def simlpe_rls(
    weights: SiMLPeWeights, a: Adaptation, train: BodySet, scales: Any = None
) -> SiMLPeRLSPredictor:
    """``simlpe-rls`` with setting `a`, fitted (W) on `train`."""
    F0 = (a.gain if a.gain > 0 else 1e-9) * gain_unit(weights, train)
    pred = SiMLPeRLSPredictor(
        weights, F0=F0, lam1=a.lam1, reset=a.reset, scales=scales, backend=BACKEND
    )
    return pred.fit(train)


def _run(
    pred: SiMLPeRLSPredictor, trials: BodySet, features: list[Any] | None = None
) -> list[BodyForecast]:
    pred.min_history = max(pred.min_history, scoring_history(trials.name))
    feats = features or [None] * len(trials)
    return [pred.run_trial(t.positions, t.label, f) for t, f in zip(trials, feats, strict=True)]


def _grid(quick: bool) -> tuple[Adaptation, ...]:
    return QUICK_GRID if quick else SIMLPE_GRID


def select_simlpe(
    train: BodySet,
    fold_nets: dict[int, SiMLPeWeights],
    n_folds: int,
    quick: bool,
    path: str | None = None,
) -> BodySelection:
    """Choose ``simlpe-rls``'s setting and calibration on the training trials (see the
    module); written to `path` (atomically) when given."""
    feats: dict[int, list[Any]] = {}

    def runner(f: int, a: Adaptation, fit: BodySet, val: BodySet) -> list[BodyForecast]:
        if f not in feats:  # the features, once for every setting
            shared = SiMLPePredictor(fold_nets[f])
            feats[f] = [shared.precompute(t.positions) for t in val]
        return _run(simlpe_rls(fold_nets[f], a, fit), val, feats[f])

    L = len(fold_nets[0].leads)
    return choose_setting(train, n_folds, _grid(quick), "simlpe-rls", runner, L, path)


_CODE_FILE = "evaluation/body_simlpe.py"


def selection_path(train: BodySet, n_folds: int, quick: bool, seed: int, leads: Any) -> Path:
    """The cache file of a ``simlpe-rls`` selection (keyed by data, grid and version)."""
    h = hashlib.sha256()
    for t in train:
        h.update(t.trial_id.encode())
        h.update(take_of(t).encode())
        h.update(np.ascontiguousarray(t.positions).tobytes())
    spec = {"data": h.hexdigest(), "folds": n_folds, "quick": quick, "seed": seed,
            "leads": list(lead_frames(leads)), "grid": [asdict(a) for a in _grid(quick)],
            "config": asdict(SIMLPE_QUICK if quick else SIMLPE_CONFIG),
            "history": scoring_history(train.name), "v": __version__,
            "code": code_hash(*TRAINING_CODE, *SIMLPE_CODE, _CODE_FILE, "evaluation/body.py",
                              "predictors/body_conformal.py")}  # fmt: skip
    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]
    return cache_dir() / "selection" / f"simlpe-{train.name}-{key}.json"


def build_simlpe_method(
    method: str, weights: SiMLPeWeights, train: BodySet, selection: BodySelection | None
) -> BodyPredictor:
    """``simlpe`` or ``simlpe-rls`` fitted on the training trials."""
    if method == "simlpe":
        return SiMLPePredictor(weights).fit(train)
    if method == "simlpe-rls":
        if selection is None:
            raise ValueError("simlpe-rls needs its selection")
        pred = simlpe_rls(weights, selection.adaptation, train, scales=selection.scales)
        return BodyConformalPredictor(pred, gamma=selection.aci_step, early=selection.aci_early)
    raise ValueError(f"unknown siMLPe method {method!r}; choose from {list(SIMLPE_METHODS)}")


def _network_task(trials: BodySet, seed: int, quick: bool, leads: Any) -> SiMLPeWeights:
    return simlpe_network(trials, seed, quick, leads)


def _selection_task(
    train: BodySet, nets: dict[int, SiMLPeWeights], n_folds: int, quick: bool, path: str
) -> BodySelection:
    return select_simlpe(train, nets, n_folds, quick, path)


def simlpe_stage(
    methods: list[str],
    sets: dict[int, tuple[BodySet, BodySet]],
    n_folds: int,
    quick: bool,
    leads: Any,
    run: dict[str, Any],
    timings: list[dict[str, Any]],
) -> dict[int, tuple[SiMLPeWeights, BodySelection | None]]:
    """The networks (and, for ``simlpe-rls``, the fold networks and the selection) of every
    seed of `sets`; the stages' times are appended to `timings`."""
    from .tasks import run_tasks

    if not any(m in SIMLPE_METHODS for m in methods):
        return {}
    adapt = "simlpe-rls" in methods
    tasks: list[tuple[Any, ...]] = []
    tags: list[tuple[int, str]] = []
    paths: dict[int, Path] = {}
    cached: dict[int, BodySelection | None] = {}
    for s, (train, _) in sets.items():
        tasks.append((train, s, quick, leads))
        tags.append((s, "all"))
        paths[s] = selection_path(train, n_folds, quick, s, leads)
        cached[s] = cached_body_selection(paths[s]) if adapt else None
        if adapt and cached[s] is None:
            for f, (fit_idx, _) in enumerate(body_folds(train, n_folds)):
                tasks.append((BodySet([train[i] for i in fit_idx], train.name), s, quick, leads))
                tags.append((s, f"fold{f}"))
    out = run_tasks(_network_task, tasks, desc="siMLPe networks", **run)
    nets: dict[int, SiMLPeWeights] = {}
    folds: dict[int, dict[int, SiMLPeWeights]] = {s: {} for s in sets}
    for (s, tag), (w, sec) in zip(tags, out, strict=True):
        timings.append({"seed": s, "dataset": sets[s][0].name, "stage": "simlpe networks",
                        "seconds": sec})  # fmt: skip
        if tag == "all":
            nets[s] = w
        else:
            folds[s][int(tag[4:])] = w
    todo = [s for s in sets if adapt and cached[s] is None]
    sel_out = run_tasks(
        _selection_task,
        [(sets[s][0], folds[s], n_folds, quick, str(paths[s])) for s in todo],
        desc="simlpe-rls selection",
        **run,
    )
    sels = dict(cached)
    for s, (sel, sec) in zip(todo, sel_out, strict=True):
        sels[s] = sel
        timings.append({"seed": s, "dataset": sets[s][0].name, "stage": "simlpe selection",
                        "seconds": sec})  # fmt: skip
    return {s: (nets[s], sels[s]) for s in sets}
