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
import time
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
from .body import cached_body_selection
from .body_selection import BodySelection, FoldRuns, body_folds, choose_setting, fold_runs, take_of
from .methods import BACKEND
from .selection import Adaptation

__all__ = [
    "SIMLPE_CONFIG",
    "SIMLPE_GRID",
    "SIMLPE_HISTORY",
    "SIMLPE_METHODS",
    "SimlpeStage",
    "build_simlpe_method",
    "scoring_history",
    "select_simlpe",
    "simlpe_fold",
    "simlpe_network",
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
    weights: SiMLPeWeights,
    a: Adaptation,
    train: BodySet,
    scales: Any = None,
    backend: str = BACKEND,
) -> SiMLPeRLSPredictor:
    """``simlpe-rls`` with setting `a`, fitted (W) on `train` (the evaluation's backend)."""
    F0 = (a.gain if a.gain > 0 else 1e-9) * gain_unit(weights, train)
    pred = SiMLPeRLSPredictor(
        weights, F0=F0, lam1=a.lam1, reset=a.reset, scales=scales, backend=backend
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
    module), fold after fold (the evaluation runs the folds as parallel tasks,
    :func:`simlpe_fold`); written to `path` (atomically) when given."""
    k = len(body_folds(train, n_folds))
    folds = [simlpe_fold(train, fold_nets[f], f, n_folds, quick) for f in range(k)]
    return choose_setting(train, _grid(quick), "simlpe-rls", folds, _rate(train), path)


def simlpe_fold(
    train: BodySet, weights: SiMLPeWeights, f: int, n_folds: int, quick: bool
) -> FoldRuns:
    """Fold `f` of :func:`select_simlpe` (`weights`: the fold's network)."""
    feats: list[Any] = []

    def runner(a: Adaptation, fit: BodySet, val: BodySet) -> list[BodyForecast]:
        if not feats:  # the features, once for every setting
            shared = SiMLPePredictor(weights)
            feats.extend(shared.precompute(t.positions) for t in val)
        return _run(simlpe_rls(weights, a, fit), val, feats)

    return fold_runs(train, n_folds, f, _grid(quick), runner)


def _rate(train: BodySet) -> float:
    from .body import BODY_RATES

    return BODY_RATES.get(train.name, 30.0)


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
                              "predictors/body.py", "predictors/body_conformal.py",
                              "predictors/conformal.py", "predictors/conformal_kernel.py",
                              "evaluation/body_selection.py")}  # fmt: skip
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


class SimlpeStage:
    """The siMLPe networks (and, for ``simlpe-rls``, the fold networks and the selection)
    of every seed of `sets`, as tasks that the whole-body stage runs in the same phases
    as its own networks and selection (so that two workers share them):
    :meth:`network_tasks`, then :meth:`take_networks` with their results;
    :meth:`selection_tasks`, then :meth:`take_selections`; :attr:`result` per seed
    ``(weights, selection)``. The stages' times are appended to the given timings."""

    def __init__(
        self, methods: list[str], sets: dict[int, tuple[BodySet, BodySet]], n_folds: int,
        quick: bool, leads: Any,
    ) -> None:  # fmt: skip
        self.sets, self.n_folds, self.quick = sets, n_folds, quick
        self.adapt = "simlpe-rls" in methods
        self._nets: list[tuple[Any, ...]] = []
        self._tags: list[tuple[int, str]] = []
        self._paths: dict[int, Path] = {}
        self.result: dict[int, tuple[SiMLPeWeights, BodySelection | None]] = {}
        self._folds: dict[int, dict[int, SiMLPeWeights]] = {s: {} for s in sets}
        self._cached: dict[int, BodySelection | None] = {}
        if not any(m in SIMLPE_METHODS for m in methods):
            return
        for s, (train, _) in sets.items():
            self._nets.append((train, s, quick, leads))
            self._tags.append((s, "all"))
            self._paths[s] = selection_path(train, n_folds, quick, s, leads)
            self._cached[s] = cached_body_selection(self._paths[s]) if self.adapt else None
            if self.adapt and self._cached[s] is None:
                for f, (fit_idx, _) in enumerate(body_folds(train, n_folds)):
                    fit = BodySet([train[i] for i in fit_idx], train.name)
                    self._nets.append((fit, s, quick, leads))
                    self._tags.append((s, f"fold{f}"))

    def network_tasks(self) -> list[tuple[Any, ...]]:
        """Tasks of :func:`~nnrls.evaluation.tasks.call`: every network to train."""
        return [(_network_task, *t) for t in self._nets]

    def take_networks(self, out: list[tuple[Any, float]], timings: list[dict[str, Any]]) -> None:
        """The results of :meth:`network_tasks`, in their order."""
        for (s, tag), (w, sec) in zip(self._tags, out, strict=True):
            timings.append({"seed": s, "dataset": self.sets[s][0].name,
                            "stage": "simlpe networks", "seconds": sec})  # fmt: skip
            if tag == "all":
                self.result[s] = (w, self._cached.get(s))
            else:
                self._folds[s][int(tag[4:])] = w

    @property
    def cold(self) -> bool:
        """Whether ``simlpe-rls``'s selection is made in this run (not in the cache)."""
        return self.adapt and any(c is None for c in self._cached.values())

    @property
    def _todo(self) -> list[int]:
        return [s for s in self.result if self.adapt and self._cached[s] is None]

    def selection_tasks(self) -> list[tuple[Any, ...]]:
        """Tasks of :func:`~nnrls.evaluation.tasks.call`: every fold of every selection."""
        return [(simlpe_fold, self.sets[s][0], self._folds[s][f], f, self.n_folds, self.quick)
                for s in self._todo for f in sorted(self._folds[s])]  # fmt: skip

    def take_selections(self, out: list[tuple[Any, float]], timings: list[dict[str, Any]]) -> None:
        """The results of :meth:`selection_tasks`, in their order: the choice from them."""
        done = iter(out)
        for s in self._todo:
            train = self.sets[s][0]
            runs = [next(done) for _ in self._folds[s]]
            t0 = time.perf_counter()
            sel = choose_setting(train, _grid(self.quick), "simlpe-rls", [r for r, _ in runs],
                                 _rate(train), str(self._paths[s]))  # fmt: skip
            self.result[s] = (self.result[s][0], sel)
            for sec in [*(sec for _, sec in runs), time.perf_counter() - t0]:
                timings.append({"seed": s, "dataset": train.name, "stage": "simlpe selection",
                                "seconds": sec})  # fmt: skip
