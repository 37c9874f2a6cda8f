"""The grouped selection of the whole-body adaptive rows (``rls-paa-cv``, ``simlpe-rls``).

Folds of whole takes or styles (:func:`body_folds`); on each fold every setting of a grid
is fitted on the fold's training trials and run on its held-out trials
(:func:`fold_runs`: one fold, a task of its own in the evaluation), and
:func:`choose_setting` takes the setting of lowest mean held-out MPJPE, the calibration
scales of its held-out forecasts and the online calibration's step and first phase
(:func:`~nnrls.predictors.body_conformal.choose_step`). A fold keeps only what the
choice needs of its forecasts: the MPJPE and the squared radii
(:class:`~nnrls.predictors.body_conformal.Radii`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..data.body import BodySet, BodyTrial
from ..gaussian import chi2_quantile
from ..predictors.body import BodyForecast
from ..predictors.body_conformal import Radii, choose_step
from .selection import ACI_STEP, Adaptation, save_selection

__all__ = ["ACI_EARLY_S", "ACI_PHASE_S", "ACI_STEPS", "BodySelection", "FoldRuns",
           "body_folds", "choose_setting", "fold_runs", "take_of"]  # fmt: skip

#: The online calibration's steps, and its first phase of a trial (seconds; 0: none),
#: that the whole-body selection replays on its folds; the phase its gap is scored in.
ACI_STEPS, ACI_EARLY_S, ACI_PHASE_S = (0.02, 0.05), (0.0, 0.5, 1.0), 1.0


def take_of(trial: BodyTrial) -> str:
    """The unit a trial's folds keep whole: its ``meta["group"]`` (a style, a take), else
    the recording it comes from (the segments of one ASF/AMC take share it)."""
    group = trial.meta.get("group")
    if group:
        return str(group)
    return trial.source if trial.source.endswith(".amc") else trial.trial_id


def body_folds(train: BodySet, n_folds: int) -> list[tuple[list[int], list[int]]]:
    """K folds of whole takes (scikit-learn's GroupKFold, groups: :func:`take_of`), so
    that no fold is scored on a segment of a take it was trained on."""
    from sklearn.model_selection import GroupKFold

    groups = [take_of(t) for t in train]
    if len(set(groups)) < 2:  # one unit only: folds of whole trials
        groups = [t.trial_id for t in train]
    k = max(2, min(n_folds, len(set(groups))))
    idx = np.arange(len(train))
    return [
        ([int(i) for i in a], [int(i) for i in b])
        for a, b in GroupKFold(n_splits=k).split(idx, groups=groups)
    ]


def _mpjpe_cm(res: list[BodyForecast]) -> float:
    d = [np.linalg.norm(r.errors[r.valid].reshape(-1, 3), axis=1) for r in res]
    return float(100.0 * np.mean(np.concatenate(d)))


@dataclass(frozen=True)
class BodySelection:
    """The setting chosen for the whole body, its calibration and the whole table."""

    adaptation: Adaptation
    scales: tuple[float, ...]
    rows: tuple[dict[str, Any], ...]
    aci_step: float = ACI_STEP  #: the online calibration's step, chosen on the folds too
    aci_early: int = 0  #: and its first phase of a trial, in frames

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> BodySelection:
        d = json.loads(text)
        rows, step = tuple(d["rows"]), float(d.get("aci_step", ACI_STEP))
        return cls(Adaptation(**d["adaptation"]), tuple(d["scales"]), rows, step,
                   int(d.get("aci_early", 0)))  # fmt: skip


# One fold of a selection: per setting of the grid, the held-out MPJPE (cm) and the
# radii of the held-out forecasts (what the calibration's choice replays).
FoldRuns = tuple[list[float], list[list[Radii]]]


def fold_runs(
    train: BodySet, n_folds: int, f: int, grid: tuple[Adaptation, ...],
    runner: Callable[[Adaptation, BodySet, BodySet], list[BodyForecast]],
) -> FoldRuns:  # fmt: skip
    """Every setting of `grid` on fold `f` of `train`: ``runner(a, fit, val)`` runs
    setting `a` fitted on the fold's `fit` trials on its `val` trials."""
    fit_idx, val_idx = body_folds(train, n_folds)[f]
    fit = BodySet([train[i] for i in fit_idx], train.name)
    val = BodySet([train[i] for i in val_idx], train.name)
    mpjpe, radii = [], []
    for a in grid:
        res = runner(a, fit, val)
        mpjpe.append(_mpjpe_cm(res))
        radii.append([Radii.of(r) for r in res])  # a fourteenth of the forecasts
    return mpjpe, radii


def choose_setting(
    train: BodySet, grid: tuple[Adaptation, ...], candidate: str, folds: list[FoldRuns],
    fps: float, path: str | None = None,
) -> BodySelection:  # fmt: skip
    """The grouped selection of any adaptive whole-body row from its folds (`fps`: the
    frame rate of `train`): the setting of lowest mean held-out MPJPE, its calibration
    scales and the online calibration's step and phase; written to `path` (atomically)
    when given."""
    rows = [
        {"dataset": train.name, "candidate": f"{candidate} {a.label}", "fold": f,
         "metric": "mpjpe_cm", "value": v}
        for f, fold in enumerate(folds) for a, v in zip(grid, fold[0], strict=True)
    ]  # fmt: skip
    score = {a: float(np.mean([fold[0][i] for fold in folds])) for i, a in enumerate(grid)}
    best = min(score, key=lambda a: score[a])
    held = [fold[1][grid.index(best)] for fold in folds]
    d2 = np.concatenate([x.d2[x.valid] for run in held for x in run])
    scales = np.clip(np.quantile(d2, 0.95, axis=0) / chi2_quantile(0.95, 3), 1e-6, 1e6)
    rows = [{**r, "chosen": r["candidate"] == f"{candidate} {best.label}"} for r in rows]
    opts = [(g, round(e * fps)) for e in ACI_EARLY_S for g in ACI_STEPS]
    aci, gap = choose_step(held, opts, scales, phases=round(ACI_PHASE_S * fps))
    rows += [{"dataset": train.name, "fold": "all", "metric": "coverage_gap", "value": v,
              "candidate": f"{candidate} {best.label} aci step {g:g} early {e}",
              "chosen": (g, e) == aci} for (g, e), v in gap.items()]  # fmt: skip
    sel = BodySelection(best, tuple(float(s) for s in scales), tuple(rows), *aci)
    if path is not None:
        save_selection(Path(path), sel)
    return sel
