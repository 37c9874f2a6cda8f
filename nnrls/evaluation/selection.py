r"""Honest model selection: cross-validation grouped by the unit of generalization, on
training trials only.

For one data set, the training trials are split into K folds of whole units (persons,
styles or takes where the data set has them, else trials: :func:`fold_indices`,
scikit-learn's :class:`~sklearn.model_selection.GroupKFold`). For
every network parameterization of :data:`CANDIDATES` a network is trained per fold, on
the other folds' trials (cached like every network), and every adaptation setting of
:data:`GRID` (the gain, the forgetting factor, reset or keep across trials) runs the
causal protocol on the held-out fold. The configuration with the lowest mean MSEE over
the folds is chosen; its network is the same parameterization trained on all training
trials. Then, on the same folds:

* **calibration**: the noise level does not move the mean forecast, so it is chosen
  afterwards: a scale per horizon of the forecast covariance, the 95th percentile of the
  held-out squared Mahalanobis distances over :math:`\chi^2_3(0.95)`, so that the 95 %
  ellipsoids cover 95 % of the held-out targets;
* **the aggregation** of ``mix-cv`` (:class:`~nnrls.predictors.AggregatePredictor`)
  takes the chosen network, the same network without adaptation and the kinematic
  baselines as experts; its rule (BOA or ML-Poly, neither with a tuning constant) and
  whether its weights carry over from trial to trial or per label (warmed up on
  training trials) are chosen here too
  (:data:`~nnrls.evaluation.agg_selection.AGGREGATIONS`): each runs on
  every held-out fold (up to
  :data:`~nnrls.evaluation.agg_selection.AGG_FRAMES` frames of whole trials), with its
  experts fitted on the other folds, and the lowest mean MSEE wins. Its ellipsoids and
  those of ``rls-paa-cv`` are calibrated online by adaptive conformal inference
  (:class:`~nnrls.predictors.ConformalPredictor`, step :data:`ACI_STEP`, level 0.95).

The test trials are never passed here (:func:`select` takes the training trials and
nothing else). The whole table is kept (``selection.csv`` of ``nnrls evaluate``) and
the result is cached by a hash of the training trials and the grid.

The gain of a setting is :math:`g = \phi^T F_0 \phi` on average over the training
windows, :math:`F_0 = g / \overline{\phi^T\phi}\; I`, so one grid serves networks of
any feature scale; :math:`g = 0` is the network without adaptation.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..data import TrajectorySet, make_windows, trial_group
from ..data.directory import TRAINING_CODE, cache_dir, code_hash
from ..data.windows import Leads, lead_frames
from ..features import MLPFeatureMap
from ..predictors import KalmanPredictor, Predictor, SemiAdaptivePredictor
from ..predictors.result import TrialResult
from ..training import (
    PAPER_CONFIG,
    TrainConfig,
    __version__,
    train_cached,
)
from .agg_selection import (
    AGG_FRAMES,
    AGGREGATIONS,
    WARM_FRAMES,
    _aggregation,
    _choose_aggregation,
    _fold_aggregation_scores,
    build_aggregate,
    spread_trials,
)
from .grid_pass import grid_msee
from .metrics import calibration_scales
from .online_selection import GUARD, MAX_FRAMES, ONLINE_GRID, QUICK_ONLINE_GRID

__all__ = [
    "AGGREGATIONS",
    "CANDIDATES",
    "GRID",
    "Adaptation",
    "Selection",
    "build_aggregate",
    "calibration_scales",
    "candidate_config",
    "fold_indices",
    "select",
    "selected_network_predictor",
]

#: Network parameterizations (fields of :class:`~nnrls.training.TrainConfig`).
CANDIDATES: dict[str, dict[str, Any]] = {
    "paper": {},
    "abs-offset": {"normalize": True, "targets": "offset"},
    "rel-residual": {"normalize": True, "inputs": "relative", "targets": "residual"},
    # no hidden layer: RLS-PAA adapts a linear map of the window, around extrapolation
    "linear": {"hidden": (), "normalize": True, "targets": "residual"},
}
#: Mixture forgetting factors (kept for the file format: the aggregation has none).
FORGETTING = ()
#: The Kalman filters among the aggregation's experts (fitted once per data set).
PARTNERS = ("kalman-cv", "kalman-ca")
#: Held-out frames per fold every setting is scored on in a quick run (a check).
QUICK_FRAMES = 1000
#: Step size gamma of the online (conformal) calibration of the recommended methods.
ACI_STEP = 0.02
#: The name older code imported.
ONLINE_STEP = ACI_STEP


@dataclass(frozen=True)
class Adaptation:
    """One adaptation setting: mean gain g, forgetting lam1, reset at each trial or keep."""

    gain: float
    lam1: float
    reset: str

    @property
    def label(self) -> str:
        """Short name in tables."""
        if self.gain == 0.0:
            return "static"
        return f"g={self.gain:g} lam1={self.lam1:g} {self.reset}"


#: The adaptation settings tried for every candidate.
GRID: tuple[Adaptation, ...] = (Adaptation(0.0, 1.0, "trial"),) + tuple(
    Adaptation(g, lam1, reset)
    for g in (0.01, 0.1, 1.0, 10.0)
    for lam1 in (0.99, 0.998)
    for reset in ("trial", "keep")
)
#: The grid of ``--quick`` runs.
QUICK_GRID: tuple[Adaptation, ...] = (
    Adaptation(0.0, 1.0, "trial"),
    Adaptation(0.1, 0.998, "trial"),
    Adaptation(1.0, 0.99, "keep"),
)


def candidate_config(
    name: str, seed: int, epochs: int | None = None, n_past: int = 3, horizon: Leads = 3
) -> TrainConfig:
    """The training configuration of candidate `name` (for lead times `horizon`)."""
    return TrainConfig(
        seed=seed,
        progress=False,
        epochs=epochs or PAPER_CONFIG.epochs,
        n_past=n_past,
        leads=lead_frames(horizon),
        **CANDIDATES[name],
    )


def fold_indices(train: TrajectorySet, n_folds: int) -> list[tuple[list[int], list[int]]]:
    """``[(fit trials, held-out trials), ...]``: K folds of whole units of generalization
    (scikit-learn's GroupKFold over :func:`~nnrls.data.trial_group`: a person, a style or
    a take where the data set says so, else the trial), never segments of one take on
    both sides. With fewer groups than `n_folds`, one fold per group; with one group,
    folds of whole trials."""
    from sklearn.model_selection import GroupKFold

    groups = [trial_group(tr) for tr in train]
    if len(set(groups)) < 2:
        groups = [tr.trial_id for tr in train]
    k = max(2, min(n_folds, len(set(groups))))
    idx = np.arange(len(train))
    return [
        ([int(i) for i in a], [int(i) for i in b])
        for a, b in GroupKFold(n_splits=k).split(idx, groups=groups)
    ]


def train_candidate(
    dataset: str,
    candidate: str,
    trials: TrajectorySet,
    seed: int,
    epochs: int | None,
    tag: str,
    n_past: int = 3,
    horizon: Leads = 3,
) -> MLPFeatureMap:
    """A candidate's network trained on `trials` (cached by configuration and data) for
    lead times `horizon` (an int M: 1..M)."""
    w = make_windows(trials, n_past, horizon, smooth=False)
    net, _ = train_cached(
        w.S,
        w.X,
        candidate_config(candidate, seed, epochs, n_past, horizon),
        name=f"{dataset}-{candidate}-{tag}",
        meta={"dataset": dataset, "candidate": candidate, "fold": tag},
        threads=1,
    )
    return net


def gain_unit(net: MLPFeatureMap, trials: TrajectorySet) -> float:
    r""":math:`1 / \overline{\phi^T\phi}` over the windows of `trials`."""
    w = make_windows(trials, net.n_past, net.leads, smooth=False)
    phi = net.phi(w.S)
    return float(1.0 / np.mean(np.sum(phi * phi, axis=1)))


def selected_network_predictor(
    net: MLPFeatureMap,
    adaptation: Adaptation,
    train: TrajectorySet,
    *,
    backend: str = "numpy",
    msee: str = "structured",
    name: str = "rls-paa-cv",
) -> SemiAdaptivePredictor:
    """The semi-adaptable network with a setting, fitted (W) on `train`."""
    unit = gain_unit(net, train)
    F0 = (adaptation.gain if adaptation.gain > 0 else 1e-9) * unit
    return SemiAdaptivePredictor(
        net,
        F0=F0,
        lam1=adaptation.lam1,
        reset=adaptation.reset,  # type: ignore[arg-type]
        backend=backend,
        msee=msee,
        name=name,
    ).fit(train)


def _subset(ts: TrajectorySet, idx: Sequence[int]) -> TrajectorySet:
    return TrajectorySet([ts[i] for i in idx], ts.name)


def _held(train: TrajectorySet, idx: Sequence[int], quick: bool) -> TrajectorySet:
    """A fold's held-out trials (in a quick run, whole trials up to :data:`QUICK_FRAMES`
    frames, evenly spaced)."""
    held = _subset(train, idx)
    return spread_trials(held, QUICK_FRAMES) if quick else held


def _run(pred: Predictor, trials: TrajectorySet) -> list[TrialResult]:
    """The causal protocol over `trials` in order (reset="keep" carries on across them)."""
    return [pred.run_trial(tr.positions, tr.label) for tr in trials]


def _msee_cm2(results: Sequence[TrialResult]) -> float:
    """Mean squared error over the complete rows (cm^2)."""
    sq = [(r.errors[r.valid] if r.valid is not None else r.errors) ** 2 for r in results if len(r)]
    return float(1e4 * np.mean(np.concatenate(sq))) if sq else float("nan")


@dataclass(frozen=True)
class Selection:
    """What the cross-validation chose for one data set (and the whole table)."""

    dataset: str
    candidate: str
    adaptation: Adaptation
    scales: tuple[float, ...]
    forgetting: float
    mix_scales: tuple[float, ...]
    rows: tuple[dict[str, Any], ...]
    partner: str = "kalman-cv"
    #: the settings of the rows that adapt more layers (:mod:`.online_selection`)
    online: dict[str, dict[str, float]] = field(default_factory=dict)
    #: the aggregation of ``mix-cv``: its rule and reset (``agg_selection.AGGREGATIONS``)
    aggregation: tuple[str, str] = AGGREGATIONS[0]

    def to_json(self) -> str:
        d = asdict(self)
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> Selection:
        d = json.loads(text)
        return cls(
            d["dataset"],
            d["candidate"],
            Adaptation(**d["adaptation"]),
            tuple(d["scales"]),
            float(d["forgetting"]),
            tuple(d["mix_scales"]),
            tuple(d["rows"]),
            str(d.get("partner", "kalman-cv")),
            {k: dict(v) for k, v in d.get("online", {}).items()},
            _aggregation(d.get("aggregation", AGGREGATIONS[0])),
        )


#: The modules whose code makes a selection (besides the networks' :data:`TRAINING_CODE`).
SELECTION_CODE = (
    "evaluation/selection.py",
    "evaluation/online_selection.py",
    "evaluation/agg_selection.py",
    "evaluation/grid_pass.py",
    "predictors/aggregation.py",
    "predictors/semi_adaptive.py",
)


def _cache_key(
    dataset: str, train: TrajectorySet, n_folds: int, quick: bool, seed: int, dims: tuple[int, Any]
) -> str:
    h = hashlib.sha256()
    for tr in train:
        h.update(tr.trial_id.encode())
        h.update(trial_group(tr).encode())  # the folds' units
        h.update(str(tr.label).encode())
        h.update(np.ascontiguousarray(tr.positions).tobytes())
    spec = {
        "dataset": dataset,
        "data": h.hexdigest(),
        "folds": n_folds,
        "quick": quick,
        "seed": seed,
        "dims": _dims_key(dims),
        "candidates": CANDIDATES,
        "grid": [asdict(a) for a in (QUICK_GRID if quick else GRID)],
        "forgetting": FORGETTING,
        "partners": PARTNERS,
        "online": ONLINE_STEP,
        "layers": [ONLINE_GRID, QUICK_ONLINE_GRID, MAX_FRAMES, GUARD],
        "aggregations": [AGGREGATIONS, AGG_FRAMES, WARM_FRAMES, QUICK_FRAMES],
        "code": code_hash(*TRAINING_CODE, *SELECTION_CODE),
        "v": __version__,
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]


def _dims_key(dims: tuple[int, Any]) -> list[Any]:
    """N and the lead times as in the cache key: M for lead times 1..M (as before lead
    times existed), else the list of lead times."""
    leads = lead_frames(dims[1])
    if leads == tuple(range(1, leads[-1] + 1)):
        return [int(dims[0]), leads[-1]]
    return [int(dims[0]), list(leads)]


def cached_selection(
    dataset: str,
    train: TrajectorySet,
    n_folds: int,
    quick: bool,
    seed: int,
    dims: tuple[int, Any] = (3, 3),
    online: bool = True,
) -> tuple[Path, Selection | None]:
    """The cache file of a selection, and the selection if it is there and readable
    (with `online`: and has the MEKF, SGD and Adam rows' settings, made only for them)."""
    key = _cache_key(dataset, train, n_folds, quick, seed, dims)
    path = cache_dir() / "selection" / f"{dataset}-{key}.json"
    if path.is_file():
        try:
            sel = Selection.from_json(path.read_text())
            return path, sel if sel.online or not online else None
        except (ValueError, KeyError, TypeError) as exc:
            warnings.warn(
                f"the cached selection {path} is unreadable ({exc}); it is made again",
                RuntimeWarning,
                stacklevel=2,
            )
    return path, None


class _JSONable(Protocol):
    def to_json(self) -> str: ...


def save_selection(path: Path, sel: _JSONable) -> None:
    """Write a selection (anything with ``to_json``) atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(sel.to_json())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def grid_scores(
    train: TrajectorySet,
    fold_nets: dict[tuple[str, int], MLPFeatureMap],
    cand: str,
    f: int,
    n_folds: int,
    quick: bool = False,
    backend: str = "numpy",
) -> list[float]:
    """The held-out MSEE of candidate `cand` on fold `f` with every adaptation setting
    of the grid, in one bank pass (the first step of :func:`select`)."""
    fit_idx, held_idx = fold_indices(train, n_folds)[f]
    fit, held = _subset(train, fit_idx), _held(train, held_idx, quick)
    net = fold_nets[(cand, f)]

    def one(a: Adaptation) -> float:
        pred = selected_network_predictor(net, a, fit, backend=backend, msee="off")
        return _msee_cm2(_run(pred, held))

    return grid_msee(net, QUICK_GRID if quick else GRID, gain_unit(net, fit), held, one)


def choose_adaptation(
    dataset: str, scores: dict[tuple[str, int], list[float]], quick: bool = False
) -> tuple[str, Adaptation, list[dict[str, Any]]]:
    """The candidate and adaptation with the lowest mean held-out MSEE over the folds
    (`scores[(cand, fold)]`: :func:`grid_scores`), and the table's rows."""
    grid = QUICK_GRID if quick else GRID
    rows: list[dict[str, Any]] = []
    means: dict[tuple[str, Adaptation], list[float]] = {}
    for (cand, f), values in scores.items():
        for a, value in zip(grid, values, strict=True):
            means.setdefault((cand, a), []).append(value)
            rows.append(_row(dataset, f"{cand} {a.label}", f, "msee_cm2", value))
    mean = {key: float(np.mean(v)) for key, v in means.items()}
    cand, adapt = min(mean, key=lambda key: (mean[key], list(mean).index(key)))
    for r in rows:
        r["chosen"] = r["candidate"] == f"{cand} {adapt.label}"
    return cand, adapt, rows


def fold_checks(
    train: TrajectorySet,
    fold_nets: dict[tuple[str, int], MLPFeatureMap],
    kalman: dict[str, KalmanPredictor],
    cand: str,
    adapt: Adaptation,
    f: int,
    n_folds: int,
    quick: bool = False,
    backend: str = "numpy",
) -> tuple[list[TrialResult], dict[tuple[str, str], float]]:
    """The chosen setting's runs on held-out fold `f` (for the calibration) and the
    aggregation settings' scores there (the third step of :func:`select`)."""
    folds = fold_indices(train, n_folds)

    def fresh() -> SemiAdaptivePredictor:
        fit = _subset(train, folds[f][0])
        return selected_network_predictor(fold_nets[(cand, f)], adapt, fit, backend=backend)

    runs = _run(fresh(), _held(train, folds[f][1], quick))
    agg = _fold_aggregation_scores(train, folds, f, cand, fresh(), fold_nets, kalman, quick)
    return runs, agg


def assemble_selection(
    dataset: str,
    cand: str,
    adapt: Adaptation,
    rows: list[dict[str, Any]],
    checks: Sequence[tuple[list[TrialResult], dict[tuple[str, str], float]]],
    n_leads: int,
) -> Selection:
    """The selection from :func:`choose_adaptation` and every fold's :func:`fold_checks`."""
    scales = calibration_scales([r for runs, _ in checks for r in runs], n_leads)
    for h, s in enumerate(scales):
        rows.append(_row(dataset, "rls-paa-cv calibration", -1, f"scale_h{h + 1}", s, True))
    aggregation = _choose_aggregation(dataset, [agg for _, agg in checks], rows)
    return Selection(dataset, cand, adapt, tuple(float(x) for x in scales), 0.0, (),
                     tuple(rows), "aggregate", aggregation=aggregation)  # fmt: skip


def select(
    dataset: str,
    train: TrajectorySet,
    fold_nets: dict[tuple[str, int], MLPFeatureMap],
    kalman: dict[str, KalmanPredictor],
    *,
    n_folds: int,
    quick: bool = False,
    backend: str = "numpy",
) -> Selection:
    """Choose the network, adaptation, calibration and mixture of `dataset` by
    cross-validation on its training trials `train` (see the module).

    `fold_nets[(candidate, fold)]` is the candidate's network trained on the fold's fit
    trials (:func:`train_candidate` on :func:`fold_indices`); `kalman` the fitted Kalman
    filters the mixture may take as partner (:data:`PARTNERS`). Its steps run here one
    after the other (``nnrls train`` runs :func:`grid_scores` and :func:`fold_checks` as
    parallel tasks, then :func:`choose_adaptation` and :func:`assemble_selection`).
    """
    n = len(fold_indices(train, n_folds))
    scores = {(c, f): grid_scores(train, fold_nets, c, f, n_folds, quick, backend)
              for c in CANDIDATES for f in range(n)}  # fmt: skip
    cand, adapt, rows = choose_adaptation(dataset, scores, quick)
    checks = [fold_checks(train, fold_nets, kalman, cand, adapt, f, n_folds, quick, backend)
              for f in range(n)]  # fmt: skip
    return assemble_selection(dataset, cand, adapt, rows, checks, kalman[PARTNERS[0]].n_leads)


def _row(
    dataset: str, candidate: str, fold: int, metric: str, value: float, chosen: bool = False
) -> dict[str, Any]:
    return {
        "dataset": dataset,
        "candidate": candidate,
        "fold": fold,
        "metric": metric,
        "value": float(value),
        "chosen": chosen,
    }
