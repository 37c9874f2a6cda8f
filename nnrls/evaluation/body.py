"""The whole-body evaluation: ``cmu-body`` (31 joints, 120 Hz) and ``bandai-body``
(22 joints, 30 fps).

The same protocol as the one-joint sets: ``cmu-body``'s takes split by trial (80 % of
each label's trials for training, seeded) with the paper's smoothing, ``bandai-body``
split by style (one style held out, :func:`~nnrls.data.bandai.split_by_style`); the
causal protocol on the held-out trials, at the paper's horizon or at lead times in
milliseconds (``lead_ms``). The whole-body semi-adaptable network (:class:`~nnrls.predictors.body.
BodyRLSPredictor`) has its settings chosen by cross-validation grouped by trial on the
training trials only (:mod:`~nnrls.evaluation.body_selection`): a network per fold
trained on the fold's training trials, every adaptation setting of :data:`BODY_GRID` run
on the fold's held-out trials, the setting with the lowest MPJPE over the folds chosen,
and the per-horizon calibration scales taken from the chosen setting's held-out
forecasts, as is the step of the online calibration and its first phase of a trial
(:func:`~nnrls.predictors.body_conformal.choose_step`: the step of
:data:`~nnrls.evaluation.body_selection.ACI_STEPS` and phase of
:data:`~nnrls.evaluation.body_selection.ACI_EARLY_S` whose replay on those
forecasts comes closest to 0.95 at its worst lead, in the first second of the trials and
after it). The network of the test run is trained on all training trials.

Scores (rows of ``results.csv`` with a ``joint`` column: a joint group or ``all``):
``mpjpe_cm`` (mean per-joint position error, cm), ``msee_cm2`` (mean squared error per
coordinate, cm^2), ``coverage95`` (share of the 95 % ellipsoids that hold the truth), per
horizon and over all horizons, for every joint group of
:data:`~nnrls.data.body.JOINT_GROUPS` and for the whole body.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..data.bandai import BANDAI_GROUPS, load_bandai_body, split_styles
from ..data.body import JOINT_GROUPS, BodySet, BodyTrial, load_cmu_body
from ..data.directory import TRAINING_CODE, cache_dir, code_hash
from ..data.windows import lead_frames, lead_ms, leads_from_ms
from ..features import MLPFeatureMap
from ..gaussian import chi2_quantile, log_pdf_batch
from ..predictors.body import (
    BodyForecast,
    BodyPredictor,
    BodyRLSPredictor,
    body_windows,
    smooth_body,
)
from ..predictors.body_conformal import BodyConformalPredictor
from ..predictors.body_kinematic import BodyConstantVelocity, BodyKalmanCV, BodyZeroVelocity
from ..training import __version__
from .body_selection import (
    BodySelection,
    FoldRuns,
    body_folds,
    choose_setting,
    fold_runs,
    take_of,
)
from .estimate import stage_kind
from .methods import BACKEND
from .selection import GRID, QUICK_GRID, Adaptation, candidate_config

__all__ = ["BODY_DATASETS", "BODY_METHODS", "body_cold", "body_fold", "body_network",
           "build_body_method", "load_body", "score_body", "select_body",
           "stage_kind"]  # fmt: skip

#: Whole-body data sets of ``nnrls evaluate``.
BODY_DATASETS = ("cmu-body", "bandai-body")
#: Their frame rates and joint groups.
BODY_RATES = {"cmu-body": 120.0, "bandai-body": 30.0}
BODY_GROUPS = {"cmu-body": JOINT_GROUPS, "bandai-body": BANDAI_GROUPS}
#: The whole-body rows.
BODY_METHODS = ("const-velocity", "zero-velocity", "kalman-cv", "nn-static", "rls-paa-cv",
                "simlpe", "simlpe-rls")  # fmt: skip
#: What each whole-body row is, and its source (``nnrls methods``).
BODY_DESCRIPTIONS = {
    "const-velocity": "every joint extrapolated at its last velocity [baseline]",
    "zero-velocity": "the last pose repeated (Martinez, Black, Romero, CVPR 2017) [baseline]",
    "kalman-cv": "a constant-velocity Kalman filter per joint [baseline]",
    "nn-static": "the shared whole-body network, not adapted [baseline]",
    "rls-paa-cv": "each joint's last layer of the shared network adapted by RLS-PAA "
    "(settings chosen by grouped selection)",
    "simlpe": "siMLPe: DCT, temporal/spatial FC, layer norm (Guo et al., WACV 2023) [baseline]",
    "simlpe-rls": "siMLPe, its last layer adapted online by RLS-PAA with the MSEE (Guo et al.)",
}
#: The network of the whole body (a candidate of :mod:`.selection`).
BODY_CANDIDATE = "rel-residual"
#: At most this many training windows (frame x joint) are used to train a network.
MAX_WINDOWS = 20000
#: The adaptation settings tried (the one-joint grid).
BODY_GRID: tuple[Adaptation, ...] = GRID


def load_body(
    seed: int, quick: bool = False, dataset: str = "cmu-body"
) -> tuple[BodySet, BodySet]:
    """``(train, test)`` of a whole-body set: ``cmu-body`` smoothed and split by trial,
    ``bandai-body`` split by style (a few trials with `quick`)."""
    if dataset == "bandai-body":
        full = load_bandai_body()
        held = split_styles([str(t.meta["group"]) for t in full], seed)[0]
        train = BodySet([t for t in full if t.meta["group"] != held], full.name)
        test = BodySet([t for t in full if t.meta["group"] == held], full.name)
        if quick:  # two takes of each training style, three test takes
            by: dict[str, list[BodyTrial]] = {}
            for t in train:
                by.setdefault(str(t.meta["group"]), []).append(t)
            train = BodySet([t for g in sorted(by) for t in by[g][::25][:2]], train.name)
            test = BodySet(list(test)[::17][:3], test.name)
        return train, test
    if dataset != "cmu-body":
        raise ValueError(f"dataset must be one of {list(BODY_DATASETS)}, got {dataset!r}")
    full = load_cmu_body()
    smoothed = BodySet(
        [BodyTrial(smooth_body(t.positions), t.label, t.trial_id, t.joints, t.fps,
                   t.label_name, t.source, t.meta) for t in full],
        full.name,
    )  # fmt: skip
    train, test = smoothed.split(0.8, seed=seed)
    if quick:
        train = BodySet(list(train)[:6], train.name)
        test = BodySet(list(test)[:2], test.name)
    return train, test


def body_network(
    trials: BodySet, seed: int, epochs: int | None, tag: str, dims: tuple[int, Any]
) -> MLPFeatureMap:
    """The shared network trained on the pooled joints' windows of `trials` (at most
    :data:`MAX_WINDOWS`, drawn with `seed`; cached); `dims` is N and M or the lead times."""
    from ..training import train_cached

    S, X, cfg = _network_inputs(trials, seed, epochs, dims)
    name = trials.name
    net, _ = train_cached(S, X, cfg, name=f"{name}-{tag}", meta={"dataset": name, "fold": tag},
                          threads=1)  # fmt: skip
    return net


def _network_inputs(
    trials: BodySet, seed: int, epochs: int | None, dims: tuple[int, Any]
) -> tuple[FloatArray, FloatArray, Any]:
    """The windows (at most :data:`MAX_WINDOWS`) and configuration of :func:`body_network`."""
    N, M = dims
    S, X = body_windows(trials, N, M)
    if len(S) > MAX_WINDOWS:
        keep = np.sort(np.random.default_rng(seed).choice(len(S), MAX_WINDOWS, replace=False))
        S, X = S[keep], X[keep]
    return S, X, candidate_config(BODY_CANDIDATE, seed, epochs, N, M)


def _network_cached(
    trials: BodySet, seed: int, epochs: int | None, dims: tuple[int, Any], tag: str = "all"
) -> bool:
    """Whether :func:`body_network` of `trials` with `tag` is in the cache."""
    from ..training import cache_path

    S, X, cfg = _network_inputs(trials, seed, epochs, dims)
    return cache_path(S, X, cfg, name=f"{trials.name}-{tag}").is_file()


def gain_unit(net: MLPFeatureMap, trials: BodySet) -> float:
    """1 / mean(phi^T phi) over the (subsampled) training windows."""
    S, _ = body_windows(trials, net.n_past, net.leads, stride=4)
    phi = net.phi(S)
    return float(1.0 / np.mean(np.sum(phi * phi, axis=1)))


def rls_predictor(
    net: MLPFeatureMap, a: Adaptation, train: BodySet, scales: Any = None
) -> BodyRLSPredictor:
    """The whole-body semi-adaptable network with setting `a`, fitted (W) on `train`."""
    F0 = (a.gain if a.gain > 0 else 1e-9) * gain_unit(net, train)
    pred = BodyRLSPredictor(net, F0=F0, lam1=a.lam1, reset=a.reset, scales=scales, backend=BACKEND)
    return pred.fit(train)


def _run(pred: BodyPredictor, trials: BodySet) -> list[BodyForecast]:
    return [pred.run_trial(t.positions, t.label) for t in trials]


def selection_path(train: BodySet, n_folds: int, quick: bool, seed: int, dims: Any) -> Path:
    """The cache file of a whole-body selection (keyed by data, grid and version)."""
    h = hashlib.sha256()
    for t in train:
        h.update(t.trial_id.encode())
        h.update(take_of(t).encode())
        h.update(np.ascontiguousarray(t.positions).tobytes())
    leads = lead_frames(dims[1])
    dkey = (
        [dims[0], leads[-1]] if leads == tuple(range(1, leads[-1] + 1)) else [dims[0], list(leads)]
    )
    spec = {"data": h.hexdigest(), "folds": n_folds, "quick": quick, "seed": seed, "by": "take",
            "dims": dkey, "grid": [asdict(a) for a in _grid(quick)],
            "windows": MAX_WINDOWS, "v": __version__,
            "code": code_hash(*TRAINING_CODE, "evaluation/body.py", "predictors/body.py",
                              "predictors/body_conformal.py",
                              "predictors/conformal.py", "predictors/conformal_kernel.py",
                              "evaluation/body_selection.py")}  # fmt: skip
    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]
    return cache_dir() / "selection" / f"{train.name}-{key}.json"


def _grid(quick: bool) -> tuple[Adaptation, ...]:
    return QUICK_GRID if quick else BODY_GRID


def select_body(
    train: BodySet,
    fold_nets: dict[int, MLPFeatureMap],
    n_folds: int,
    quick: bool,
    path: str | None = None,
) -> BodySelection:
    """Choose the adaptation setting and calibration on the training trials (see the
    module), fold after fold (the evaluation runs the folds as parallel tasks,
    :func:`body_fold`); written to `path` (atomically) when given."""
    k = len(body_folds(train, n_folds))
    folds = [body_fold(train, fold_nets[f], f, n_folds, quick) for f in range(k)]
    rate = BODY_RATES.get(train.name, 30.0)
    return choose_setting(train, _grid(quick), BODY_CANDIDATE, folds, rate, path)


def body_fold(train: BodySet, net: MLPFeatureMap, f: int, n_folds: int, quick: bool) -> FoldRuns:
    """Fold `f` of :func:`select_body` (`net`: the fold's network)."""
    return fold_runs(train, n_folds, f, _grid(quick),
                     lambda a, fit, val: _run(rls_predictor(net, a, fit), val))  # fmt: skip


def cached_body_selection(path: Path) -> BodySelection | None:
    """The selection stored at `path`, if it is there and readable."""
    if not path.is_file():
        return None
    try:
        return BodySelection.from_json(path.read_text())
    except (ValueError, KeyError, TypeError):
        return None


def build_body_method(
    method: str, net: Any, train: BodySet, selection: BodySelection | None, seed: int = 0
) -> BodyPredictor:
    """A whole-body method fitted on the training trials (`net`: the shared network, or
    siMLPe's weights for ``simlpe`` and ``simlpe-rls``)."""
    from .body_simlpe import SIMLPE_METHODS, build_simlpe_method

    if method in SIMLPE_METHODS:
        return build_simlpe_method(method, net, train, selection)
    if selection is None:
        raise ValueError(f"{method} needs the whole-body selection")
    N, M = net.n_past, net.leads
    if method == "const-velocity":
        return BodyConstantVelocity(n_past=N, horizon=M).fit(train)
    if method == "zero-velocity":
        return BodyZeroVelocity(n_past=N, horizon=M).fit(train)
    if method == "kalman-cv":
        return BodyKalmanCV(n_past=N, horizon=M).fit(train, seed=seed)
    if method == "nn-static":
        pred = rls_predictor(net, Adaptation(0.0, 1.0, "trial"), train)
        pred.name = "nn-static"
        return pred
    if method == "rls-paa-cv":  # calibrated online, per joint and lead (as mix-cv is)
        pred = rls_predictor(net, selection.adaptation, train, scales=selection.scales)
        return BodyConformalPredictor(pred, gamma=selection.aci_step, early=selection.aci_early)
    raise ValueError(f"unknown whole-body method {method!r}; choose from {list(BODY_METHODS)}")


def score_body(
    results: list[BodyForecast], joints: tuple[str, ...], horizon: int | None = None,
    joint_groups: dict[str, tuple[str, ...]] | None = None,
) -> list[dict[str, Any]]:  # fmt: skip
    """Rows ``{horizon, joint, metric, value}``: MPJPE, MSEE and coverage per lead time
    (the forecasts' ``leads``; `horizon` is not used) and overall, for each joint group
    (default :data:`~nnrls.data.body.JOINT_GROUPS`) and the whole body."""
    leads = results[0].leads
    horizon = len(leads)
    groups = {"all": list(range(len(joints)))}
    for g, names in (joint_groups or JOINT_GROUPS).items():
        groups[g] = [joints.index(n) for n in names if n in joints]
    q = chi2_quantile(0.95, 3)
    E = np.concatenate([r.errors for r in results]) * 100.0  # (K, J, 3M) cm
    V = np.concatenate([r.valid for r in results])
    d2 = np.concatenate([_maha2_full(r, horizon) for r in results])  # (K, J, M)
    steps = np.concatenate([r.step_seconds for r in results])
    rows: list[dict[str, Any]] = []
    for g, idx in groups.items():
        if not idx:
            continue
        e, v, m = E[:, idx], V[:, idx], d2[:, idx]
        eh = e[v].reshape(-1, horizon, 3)  # (rows, M, 3)
        mh = m[v]
        norms = np.linalg.norm(eh, axis=2)
        for b, h in [*enumerate(leads), (-1, "all")]:
            sl = slice(None) if h == "all" else slice(b, b + 1)
            for metric, value in (
                ("mpjpe_cm", np.mean(norms[:, sl])),
                ("msee_cm2", np.mean(eh[:, sl] ** 2)),
                ("coverage95", np.mean(mh[:, sl] <= q)),
            ):
                rows.append({"horizon": h, "joint": g, "metric": metric, "value": float(value)})
    rows.append({"horizon": "all", "joint": "all", "metric": "step_us",
                 "value": float(np.median(steps) * 1e6)})  # fmt: skip
    return rows


def _maha2_full(r: BodyForecast, horizon: int) -> FloatArray:
    K, J, _ = r.errors.shape
    out = np.full((K, J, horizon), np.nan)
    e, C = r.errors[r.valid], r.covs[r.valid]
    for h in range(horizon):
        out[r.valid, h] = log_pdf_batch(e[:, 3 * h : 3 * h + 3], C[:, h]).maha2
    return out


# ---------------------------------------------------------------------- the stage
def _network_task(trials: BodySet, seed: int, epochs: int | None, tag: str, dims: Any) -> Any:
    return body_network(trials, seed, epochs, tag, dims)


def _method_task(
    method: str, net: Any, train: BodySet, test: BodySet, selection: BodySelection | None,
    seed: int, keep: bool = True,
) -> tuple[list[dict[str, Any]], list[BodyForecast] | None]:  # fmt: skip
    """The scores of one method on the test trials, and (with `keep`) its forecasts."""
    from .body_simlpe import scoring_history

    pred = build_body_method(method, net, train, selection, seed=seed)
    pred.min_history = max(pred.min_history, scoring_history(test.name))  # the same frames
    res = _run(pred, test)
    rows = score_body(res, test.joints, joint_groups=BODY_GROUPS.get(test.name))
    return rows, res if keep else None


#: The methods whose forecasts the whole-body figure draws (the first that ran).
FIGURE_METHODS = ("simlpe-rls", "rls-paa-cv")


@dataclass
class BodyRun:
    """What the whole-body stage produced (the first seed's forecasts by the first method
    of :data:`FIGURE_METHODS` that ran, for the figure)."""

    rows: list[dict[str, Any]]
    selection_rows: list[dict[str, Any]]
    forecasts: dict[str, list[BodyForecast]]
    test: BodySet | None
    timings: list[dict[str, Any]]
    #: whether the run made (rather than read from the cache) the selection of the body
    #: network (``"body"``) and siMLPe's (``"simlpe"``), for the cost book
    cold: dict[str, bool] = field(default_factory=dict)


@functools.lru_cache(maxsize=8)
def _loaded(seed: int, quick: bool, dataset: str) -> tuple[BodySet, BodySet]:
    """:func:`load_body`, once per :func:`~nnrls.evaluation.evaluate` (the time estimate,
    the horizon and the planning study read the same; the evaluation clears it at its
    start and end, so that a changed data folder is read again)."""
    return load_body(seed, quick, dataset)


def body_cold(
    dataset: str, seeds: tuple[int, ...], methods: list[str], *, quick: bool, n_folds: int,
    dims: tuple[int, Any], lead_ms_asked: Any = None,
) -> dict[str, bool]:  # fmt: skip
    """Whether :func:`run_body` with these arguments would make (``True``) or read from
    the cache the selection of the body network (``"body"``, with its fold networks) and
    of siMLPe (``"simlpe"``), and the body network (``"networks"``): what the time
    estimate needs to know before the run."""
    from ..data import DataCorruptError, DataNotFoundError
    from .body_simlpe import SIMLPE_METHODS
    from .body_simlpe import selection_path as simlpe_path

    if lead_ms_asked is not None:
        dims = (dims[0], leads_from_ms(lead_ms_asked, BODY_RATES[dataset]))
    out = {"body": False, "simlpe": False, "networks": False}
    epochs = 5 if quick else None
    for s in seeds:
        try:
            train = _loaded(s, quick, dataset)[0]
        except (DataNotFoundError, DataCorruptError):  # the run will skip the set
            return dict.fromkeys(out, True)
        made = cached_body_selection(selection_path(train, n_folds, quick, s, dims)) is None
        out["body"] |= made
        nets = [(train, "all")] + (
            [
                (BodySet([train[i] for i in fit], train.name), f"fold{f}")
                for f, (fit, _) in enumerate(body_folds(train, n_folds))
            ]
            if made
            else []
        )  # the folds' too, when they are trained
        out["networks"] |= any(not _network_cached(t, s, epochs, dims, tag) for t, tag in nets)
        if "simlpe-rls" in methods:
            sp = simlpe_path(train, n_folds, quick, s, dims[1])
            out["simlpe"] |= cached_body_selection(sp) is None
        elif any(m in SIMLPE_METHODS for m in methods):
            out["simlpe"] |= out["body"]  # its network only: as cold as the rest
    return out


def run_body(
    seeds: tuple[int, ...],
    methods: list[str],
    *,
    quick: bool,
    n_folds: int,
    dims: tuple[int, Any],
    run: dict[str, Any],
    dataset: str = "cmu-body",
    lead_ms_asked: Any = None,
    lead_set: str = "horizon",
    keep_forecasts: bool = True,
) -> BodyRun:
    """The whole-body evaluation of `dataset` for every seed (networks, selection,
    methods), each stage's tasks run in parallel by
    :func:`~nnrls.evaluation.tasks.run_tasks`; `lead_ms_asked` replaces the horizon of
    `dims` by lead times in milliseconds at the data set's frame rate; `keep_forecasts`:
    keep the first seed's forecasts by the first of :data:`FIGURE_METHODS` that runs."""
    from .body_simlpe import SIMLPE_METHODS, SimlpeStage
    from .tasks import call, run_tasks

    epochs = 5 if quick else None
    rate = BODY_RATES[dataset]
    asked: dict[int, float] = {}
    if lead_ms_asked is not None:
        dims = (dims[0], leads_from_ms(lead_ms_asked, rate))
        for v in lead_ms_asked:
            asked.setdefault(leads_from_ms([v], rate)[0], float(v))
    ms = dict(zip(lead_frames(dims[1]), lead_ms(lead_frames(dims[1]), rate), strict=True))
    sets = {s: _loaded(s, quick, dataset) for s in seeds}
    net_tasks: list[tuple[Any, ...]] = []
    paths: dict[int, Path] = {}
    cached: dict[int, BodySelection | None] = {}
    for s, (train, _) in sets.items():
        net_tasks.append((train, s, epochs, "all", dims))
        paths[s] = selection_path(train, n_folds, quick, s, dims)
        cached[s] = cached_body_selection(paths[s])
        if cached[s] is None:
            for f, (fit_idx, _) in enumerate(body_folds(train, n_folds)):
                fit = BodySet([train[i] for i in fit_idx], train.name)
                net_tasks.append((fit, s, epochs, f"fold{f}", dims))
    trained = any(not _network_cached(t, s, e, d, tag) for t, s, e, tag, d in net_tasks)
    sim = SimlpeStage(methods, sets, n_folds, quick, dims[1])  # its tasks share the phases
    n = len(net_tasks)
    net_out = run_tasks(call, [(_network_task, *t) for t in net_tasks] + sim.network_tasks(),
                        desc="whole-body networks", **run)  # fmt: skip
    timings: list[dict[str, Any]] = []
    nets: dict[int, MLPFeatureMap] = {}
    folds: dict[int, dict[int, MLPFeatureMap]] = {s: {} for s in seeds}
    for (_, s, _, tag, _), (net, sec) in zip(net_tasks, net_out[:n], strict=True):
        timings.append({"seed": s, "dataset": dataset, "stage": "networks", "seconds": sec})
        if tag == "all":
            nets[s] = net
        else:
            folds[s][int(tag[4:])] = net
    sim.take_networks(net_out[n:], timings)
    todo = [s for s in seeds if cached[s] is None]  # every fold of every selection a task
    sel_tasks = [(body_fold, sets[s][0], folds[s][f], f, n_folds, quick)
                 for s in todo for f in sorted(folds[s])]  # fmt: skip
    sel_out = run_tasks(call, sel_tasks + sim.selection_tasks(), desc="whole-body selection",
                        **run)  # fmt: skip
    sels = {s: c for s, c in cached.items() if c is not None}
    done = iter(sel_out)
    for s in todo:
        outs = [next(done) for _ in folds[s]]
        t0 = time.perf_counter()  # the choice from the folds, here
        sels[s] = choose_setting(sets[s][0], _grid(quick), BODY_CANDIDATE, [o for o, _ in outs],
                                 rate, str(paths[s]))  # fmt: skip
        for sec in [*(sec for _, sec in outs), time.perf_counter() - t0]:
            timings.append({"seed": s, "dataset": dataset, "stage": "selection", "seconds": sec})
    sim.take_selections(list(done), timings)

    of = {s: (nets[s], sels[s]) for s in seeds}
    pick = {m: sim.result if m in SIMLPE_METHODS else of for m in methods}  # siMLPe's own
    # the forecasts travel back only where the figure uses them (a method's forecasts at
    # 1 s on bandai-body's test style are about 100 MB)
    drawn = next((m for m in FIGURE_METHODS if m in methods), None) if keep_forecasts else None
    tasks = [(m, pick[m][s][0], *sets[s], pick[m][s][1], s, s == seeds[0] and m == drawn)
             for s in seeds for m in methods]  # fmt: skip
    out = run_tasks(_method_task, tasks, desc="whole-body methods", **run)
    rows: list[dict[str, Any]] = []
    forecasts: dict[str, list[BodyForecast]] = {}
    for (m, *_, s, _), ((r, res), sec) in zip(tasks, out, strict=True):
        base = {"seed": s, "dataset": dataset, "method": m, "protocol": "causal",
                "axis": "all", "lead_set": lead_set}  # fmt: skip
        rows += [{**base, **x, "lead_ms": ms.get(x["horizon"], float("nan")),
                  "lead_asked_ms": asked.get(x["horizon"], float("nan"))} for x in r]  # fmt: skip
        timings.append({"seed": s, "dataset": dataset, "stage": m, "seconds": sec})
        if res is not None:
            forecasts[m] = res
    sel_rows = [{"seed": s, **r} for s in seeds for r in sels[s].rows]
    cold = {"body": bool(todo), "simlpe": sim.cold if sim.adapt else bool(todo),
            "networks": trained}  # fmt: skip
    return BodyRun(rows, sel_rows, forecasts, sets[seeds[0]][1], timings, cold)
