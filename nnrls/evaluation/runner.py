"""Run every method on every data set under the protocols, and collect the scores.

:func:`evaluate` works in stages, each a set of independent tasks run in parallel
(joblib's processes with ``jobs``, or a Dask cluster with ``scheduler``):

1. load each data set (skipping, with a reason, those whose files are missing);
2. train or load its networks (:func:`~nnrls.evaluation.methods.train_networks`), and
   those of the cross-validation: every candidate on every fold and on all training
   trials (:mod:`~nnrls.evaluation.selection`; skipped when the selection is cached);
3. fit what several methods share, once per data set (the Kalman noise levels);
4. select the recommended methods' settings by cross-validation on the training trials
   (cached);
5. fit every method on the training trials and run it on the held-out trials.

Every task is deterministic given the seed and pins BLAS to one thread, so the results
are the same for any number of jobs and on any scheduler (the step times aside).
``seeds`` repeats the whole run for several seeds; every row carries its seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd

from ..data import (
    DataCorruptError,
    DataNotFoundError,
    TrajectorySet,
    list_datasets,
    load_dataset,
    prepare,
    trial_group,
)
from ..data.glitches import mark_glitches
from ..data.windows import lead_frames, leads_from_ms
from ..predictors import PROTOCOLS
from .body import BODY_DATASETS, BODY_METHODS, run_body
from .body import _loaded as loaded_bodies
from .body_simlpe import SIMLPE_METHODS
from .estimate import format_minutes, record
from .method_runs import frame_rate, method_task
from .methods import (
    BACKEND,
    DEFAULT_METHODS,
    METHODS,
    ONLINE_SELECTED,
    SELECTED,
    SHARED_FITS,
    Networks,
    train_networks,
)
from .online_selection import select_online
from .plan import body_stages as _body_stages
from .plan import count_of as _n
from .plan import estimate_line as _estimate_line
from .plan import network_cached as _network_cached
from .plan import planned_stages as _planned
from .plan import planning_cold as _planning_cold
from .results import (
    CALIBRATION_LEVELS,
    COLUMNS,
    PLANNING_DATASETS,
    PLANNING_METHODS,
    PLANNING_MS,
    DatasetInfo,
    EvaluationResult,
    msee_table,
)
from .selection import (
    CANDIDATES,
    PARTNERS,
    Selection,
    cached_selection,
    fold_indices,
    save_selection,
    select,
    train_candidate,
)
from .tasks import run_tasks

__all__ = [
    "CALIBRATION_LEVELS",
    "PLANNING_DATASETS",
    "PLANNING_METHODS",
    "PLANNING_MS",
    "DatasetInfo",
    "EvaluationResult",
    "evaluate",
    "msee_table",
    "run_tasks",
]


def _subset(ts: TrajectorySet, n: int, seed: int) -> TrajectorySet:
    if len(ts) <= n:
        return ts
    part, _ = ts.split(n / len(ts), seed=seed)
    return part


def _networks_task(
    name: str, train: TrajectorySet, epochs: int | None, seed: int, dims: tuple[int, Any]
) -> Networks:
    # one torch thread per task (and torch is not imported when the cache has them)
    N, M = dims
    return train_networks(name, train, epochs=epochs, seed=seed, threads=1, n_past=N, horizon=M)


def _network_or_candidate(kind: str, args: tuple[Any, ...]) -> Any:
    return _networks_task(*args) if kind == "paper" else _candidate_task(*args)


def _fit_task(fit: str, train: TrajectorySet, quick: bool, dims: tuple[int, Any]) -> Any:
    return SHARED_FITS[fit](train, quick, *dims)


def _candidate_task(*args: Any) -> Any:
    # (dataset, candidate, trials, seed, epochs, tag, (N, M))
    return train_candidate(*args[:-1], *args[-1])


def _selection_task(
    part: str,
    dataset: str,
    train: TrajectorySet,
    fold_nets: dict[tuple[str, int], Any],
    kalman: dict[str, Any],
    n_folds: int,
    quick: bool,
) -> Any:
    """One half of a data set's selection: ``"rls"`` (the recommended methods'
    :func:`select`) or ``"online"`` (MEKF, SGD and Adam: :func:`select_online`), run as
    separate tasks so that the two workers share the load."""
    if part == "rls":
        return select(dataset, train, fold_nets, kalman, n_folds=n_folds, quick=quick,
                      backend=BACKEND)  # fmt: skip
    paper = {f: fold_nets[("paper", f)] for f in range(len(fold_indices(train, n_folds)))}
    return select_online(dataset, train, paper, fold_indices(train, n_folds), quick)


def evaluate(
    datasets: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    protocols: Sequence[str] = PROTOCOLS,
    *,
    quick: bool = False,
    jobs: int = 1,
    seed: int = 0,
    seeds: Sequence[int] | None = None,
    scheduler: str | None = None,
    folds: int | None = None,
    n_past: int = 3,
    horizon: int = 3,
    lead_ms: Sequence[float] | None = None,
    planning_ms: Sequence[float] | None = None,
    data: dict[str, TrajectorySet] | None = None,
    extra_methods: dict[str, Callable[[TrajectorySet], Any]] | None = None,
    progress: bool = True,
    log: Any = print,
    lead_set: str | None = None,
) -> EvaluationResult:
    """Score `methods` on `datasets` (default: all) under `protocols`.

    The recommended methods (``rls-paa-cv``, ``mix-cv``) are set up by a cross-validation
    of `folds` folds of whole training trials (default 3, 2 if `quick`;
    :mod:`~nnrls.evaluation.selection`).
    `n_past` and `horizon` are N and M of every method (lead times 1..M); `lead_ms`
    replaces the horizon by lead times in milliseconds, converted to frames by each data
    set's frame rate (:func:`~nnrls.data.windows.leads_from_ms`). `planning_ms` adds a
    second study at those lead times (the default command's "planning lead times":
    100, 250, 500 and 1000 ms) on the data sets of :data:`PLANNING_DATASETS` that are
    run, with the methods of :data:`PLANNING_METHODS`, causally; its results are in
    ``planning`` and in :meth:`EvaluationResult.file_results` (``lead_set`` "planning").

    `data` adds your own trajectory sets by name (each split by trial, 80 % of each
    label's trials for training, seeded; pass ``datasets=[]`` to run only them), and
    `extra_methods` your own methods: a name and a function that takes the training
    trials and returns a fitted :class:`~nnrls.predictors.Predictor` (run beside the
    built-in methods, scored the same way; it must be picklable to run with ``jobs`` > 1
    or on a cluster: a module-level function).

    Examples
    --------
    >>> from nnrls.predictors import ConstantVelocityPredictor
    >>> def mine(train):
    ...     return ConstantVelocityPredictor().fit(train)
    >>> res = evaluate(["ti"], ["const-velocity"], ["causal"], quick=True,
    ...                extra_methods={"mine": mine}, progress=False, log=None)
    >>> sorted(set(res.results.method))
    ['const-velocity', 'mine']

    The paper's protocols (apriori, aposteriori) are run for the adaptive networks only;
    every method runs causally. `quick` uses a few trials and 5 training epochs: its
    numbers are not the paper's setting. `seeds` (default ``[seed]``) repeats the run for
    each seed (data split, generated data, networks, particle draws). `jobs` and
    `scheduler` choose how the tasks run (:func:`run_tasks`); the results do not depend
    on them.
    """
    t0 = time.perf_counter()
    if lead_set != "planning":  # a study of its own: the whole-body sets are read afresh
        loaded_bodies.cache_clear()
    log = log if log is not None else (lambda *_: None)
    user = dict(data or {})
    names = list([*list_datasets(), *BODY_DATASETS] if datasets is None else datasets)
    names += list(user)
    body_names = [n for n in names if n in BODY_DATASETS and n not in user]
    names = [n for n in names if n not in body_names]
    extra = dict(extra_methods or {})
    clash = sorted(set(extra) & set(METHODS))
    if clash:
        raise ValueError(f"extra_methods must not reuse built-in names: {clash}")
    meths = list(methods or DEFAULT_METHODS) + list(extra)
    body_extra = [] if methods else list(SIMLPE_METHODS)  # the whole body's own defaults
    seed_list = tuple(int(s) for s in (seeds if seeds else [seed]))
    N = int(n_past)
    leads_h = lead_frames(int(horizon))
    set_name = lead_set or ("lead-ms" if lead_ms is not None else "horizon")
    for m in meths:
        if m not in METHODS and m not in extra and m not in BODY_METHODS:
            raise ValueError(f"unknown method {m!r}; choose from {list(METHODS)}")
    if lead_ms is None:
        unsupported = [m for m in meths if m in METHODS and not METHODS[m].supports(N, leads_h)]
        for m in unsupported:
            log(f"skipped {m}: it does not run with n_past={N} and horizon={horizon}")
        meths = [m for m in meths if m not in unsupported]
    for p in protocols:
        if p not in PROTOCOLS:
            raise ValueError(f"unknown protocol {p!r}; choose from {list(PROTOCOLS)}")
    out = EvaluationResult(
        pd.DataFrame(columns=COLUMNS), pd.DataFrame(), quick=quick, seeds=seed_list
    )
    run = {"jobs": jobs, "scheduler": scheduler, "progress": progress, "log": log}
    timing: list[dict[str, Any]] = []
    # ---- stage 1: data
    sets: dict[tuple[int, str], tuple[TrajectorySet, TrajectorySet]] = {}
    for s in seed_list:
        for name in names:
            if name in out.skipped:
                continue
            try:
                if name in user:
                    if len(user[name]) < 3:
                        raise ValueError(
                            f"data set {name!r} has {len(user[name])} trials; evaluating "
                            "needs at least 3 (trials are split whole into training and test)"
                        )
                    train, test = user[name].split(0.8, seed=s, by_group=True)
                    shared = {trial_group(t) for t in train} & {trial_group(t) for t in test}
                    if shared and s == seed_list[0]:
                        log(f"note: {name}: test trials share {_n(len(shared), 'group')} "
                            f"(take, person) with training trials ({sorted(shared)[:3]}): "
                            "give a group column or more recordings to test on unseen "
                            "ones")  # fmt: skip
                else:
                    train, test = load_dataset(name, seed=s)
            except (DataNotFoundError, DataCorruptError) as exc:
                out.skipped[name] = str(exc)
                log(f"skipped {name}: {exc}")
                continue
            # impossible frames of the processed files become missing frames (a no-op
            # on the raw sets, cleaned when read)
            train, test = prepare(mark_glitches(train)), prepare(mark_glitches(test))
            if quick:
                train, test = _subset(train, 12, s), _subset(test, 3, s)
            sets[(s, name)] = (train, test)
    keys = list(sets)
    fps = {key: frame_rate(key[1], sets[key][0]) for key in keys}
    dims_of: dict[tuple[int, str], tuple[int, Any]] = {}
    asked_of: dict[tuple[int, str], dict[int, float]] = {}
    meths_of: dict[tuple[int, str], list[str]] = {}
    for key in keys:
        if lead_ms is None:
            dims_of[key] = (N, int(horizon))
        else:
            rate = fps[key]
            if rate is None:
                raise ValueError(f"data set {key[1]!r} has no frame rate: lead_ms needs one")
            dims_of[key] = (N, leads_from_ms(lead_ms, rate))
            # the lead asked for, per frame (the first asked that falls on the frame)
            asked_of[key] = {}
            for v in lead_ms:
                asked_of[key].setdefault(leads_from_ms([v], rate)[0], float(v))
        lf = lead_frames(dims_of[key][1])
        meths_of[key] = [
            m for m in meths if m in extra or (m in METHODS and METHODS[m].supports(N, lf))
        ]
        for m in sorted(set(meths) & set(METHODS) - set(meths_of[key])):
            if key[0] == seed_list[0]:
                log(f"skipped {m} on {key[1]}: it does not run at lead times {list(lf)}")
    # ---- stage 2: networks (the paper's; the selection's candidates and folds)
    epochs = 5 if quick else None
    n_folds = folds if folds is not None else (2 if quick else 3)  # quick: 2 unless given
    wants_cv = any(m in SELECTED for m in meths)
    # the MEKF, SGD and Adam settings: made only when one of those rows runs
    online = any(m in ONLINE_SELECTED for m in meths)
    cached: dict[tuple[int, str], tuple[str, Selection | None]] = {}
    cand_tasks: list[tuple[tuple[int, str], str, str, tuple[Any, ...]]] = []
    for key in keys if wants_cv else []:
        s, name = key
        train = sets[key][0]
        dims = dims_of[key]
        path, sel = cached_selection(name, train, n_folds, quick, s, dims, online=online)
        cached[key] = (str(path), sel)
        if sel is not None and sel.candidate != "paper":  # else trained once it is chosen
            c = sel.candidate
            cand_tasks.append((key, c, "all", (name, c, train, s, epochs, "all", dims)))
        if sel is None:
            for fold, (fit_idx, _) in enumerate(fold_indices(train, n_folds)):
                fit = TrajectorySet([train[i] for i in fit_idx], train.name)
                tag = f"fold{fold}"
                for c in CANDIDATES:
                    cand_tasks.append((key, c, tag, (name, c, fit, s, epochs, tag, dims)))
    net_tasks = [(name, sets[(s, name)][0], epochs, s, dims_of[(s, name)]) for s, name in keys]
    top = lead_set != "planning"  # the planning study is a part of the run that made it
    wanted = [
        f
        for f in SHARED_FITS
        if f in meths
        or (f in PARTNERS and wants_cv)
        or (f == "kalman-cv" and any(m.startswith("particle") for m in meths))
    ]
    cold = {key[1]: not _network_cached(t) or (wants_cv and cached[key][1] is None)
            for key, t in zip(keys, net_tasks, strict=True)}  # fmt: skip
    body_methods = [m for m in meths if m in BODY_METHODS] + body_extra
    if top:
        planned = _planned(keys, sets, cold, meths_of, wanted, wants_cv, set_name, online)
        plan_names = [n for n in PLANNING_DATASETS if n in names + body_names]
        body_run = body_names if body_methods else []  # the whole-body sets that will run
        planned += _body_stages(body_run, seed_list, body_methods, meths + body_extra, set_name,
                                quick=quick, n_folds=n_folds, dims=(N, int(horizon)),
                                lead_ms_asked=lead_ms)  # fmt: skip
        if planning_ms is not None:
            plan_m = [m for m in meths if m in PLANNING_METHODS or m in BODY_METHODS]
            pcold = _planning_cold(keys, sets, fps, planning_ms, N, epochs, n_folds, quick,
                                   any(m in SELECTED for m in plan_m))  # fmt: skip
            planned += _body_stages(
                [n for n in plan_names if n not in body_names or n in body_run], seed_list,
                body_methods, plan_m + body_extra, "planning", quick=quick, n_folds=n_folds,
                dims=(N, int(horizon)), lead_ms_asked=planning_ms,
                one_joint_cold=lambda n: pcold.get(n, True), bodies=body_run,
            )  # fmt: skip
        guess, line = _estimate_line(planned, cold, quick=quick, jobs=jobs, body=body_names)
        log(line)
    net_out = run_tasks(
        _network_or_candidate,
        [("paper", t) for t in net_tasks] + [("candidate", t[3]) for t in cand_tasks],
        desc="networks",
        **run,
    )
    nets = {key: n for key, (n, _) in zip(keys, net_out[: len(keys)], strict=True)}
    fold_nets: dict[tuple[int, str], dict[tuple[str, int], Any]] = {key: {} for key in keys}
    for (key, c, tag, _), (net, sec) in zip(cand_tasks, net_out[len(keys) :], strict=True):
        stage = "networks (selection)"
        timing.append({"seed": key[0], "dataset": key[1], "stage": stage, "seconds": sec})
        if tag == "all":
            nets[key].candidates[c] = net
        else:
            fold_nets[key][(c, int(tag[4:]))] = net
    for key in keys if wants_cv else []:
        nets[key].candidates["paper"] = nets[key].rls
    for (s, name), (n, sec) in zip(keys, net_out[: len(keys)], strict=True):
        timing.append({"seed": s, "dataset": name, "stage": "networks", "seconds": sec})
        if s == seed_list[0]:
            train, test = sets[(s, name)]
            out.info[name] = DatasetInfo(name, len(train), len(test), test.n_frames, n.cached, sec)
            out.tests[name], out.trains[name], out.networks[name] = test, train, n
    # ---- stage 3: shared fits (only those a chosen method uses)
    fit_keys = [(key, f) for key in keys for f in wanted]
    fit_out = run_tasks(
        _fit_task,
        [(f, sets[key][0], quick, dims_of[key]) for key, f in fit_keys],
        desc="shared fits",
        **run,
    )
    fits: dict[tuple[int, str], dict[str, Any]] = {key: {} for key in keys}
    for (key, f), (value, sec) in zip(fit_keys, fit_out, strict=True):
        fits[key][f] = value
        timing.append({"seed": key[0], "dataset": key[1], "stage": f"fit {f}", "seconds": sec})
    # ---- stage 4: the selection (cross-validation on the training trials only)
    sel_keys = [key for key in keys if wants_cv and cached[key][1] is None]
    sel_args = [
        (part, key[1], sets[key][0], fold_nets[key], {p: fits[key][p] for p in PARTNERS},
         n_folds, quick)
        for key in sel_keys
        for part in ("rls", "online")[: 2 if online else 1]
    ]  # fmt: skip
    sel_out = run_tasks(_selection_task, sel_args, desc="selection", **run)
    for key in keys if wants_cv else []:
        sel = cached[key][1]
        if sel is not None:
            out.selections[key] = sel
    parts = iter(sel_out)
    for key in sel_keys:
        sel, sec = next(parts)
        timing.append({"seed": key[0], "dataset": key[1], "stage": "selection", "seconds": sec})
        if online:
            (choices, online_rows), sec = next(parts)
            sel = replace(sel, rows=sel.rows + tuple(online_rows), online=choices)
            timing.append({"seed": key[0], "dataset": key[1], "stage": "selection (online)",
                           "seconds": sec})  # fmt: skip
        save_selection(Path(cached[key][0]), sel)
        out.selections[key] = sel
    # the chosen candidates' networks on all training trials (the paper's is made)
    chosen = [(k, c) for k in sel_keys if (c := out.selections[k].candidate) != "paper"]
    made = run_tasks(_candidate_task, [(k[1], c, sets[k][0], k[0], epochs, "all", dims_of[k])
                                       for k, c in chosen], desc="networks (chosen)",
                     **run)  # fmt: skip
    for (key, c), (net, sec) in zip(chosen, made, strict=True):
        nets[key].candidates[c] = net
        timing.append({"seed": key[0], "dataset": key[1], "stage": "networks (selection)",
                       "seconds": sec})  # fmt: skip
    # ---- stage 5: methods
    tasks = [
        (name, m, nets[(s, name)], *sets[(s, name)], list(protocols), s, quick, fits[(s, name)],
         out.selections.get((s, name)), extra.get(m), fps[(s, name)], set_name,
         asked_of.get((s, name)))
        for s, name in keys
        for m in meths_of[(s, name)]
    ]  # fmt: skip
    res = run_tasks(method_task, tasks, desc="evaluate", **run)
    rows: list[dict[str, Any]] = []
    calib: list[dict[str, Any]] = []
    sums: list[dict[str, Any]] = []
    for task, ((r, c, sm, kept), sec) in zip(tasks, res, strict=True):
        name, method, s = task[0], task[1], task[6]
        rows += r
        calib += c
        sums += sm
        timing.append({"seed": s, "dataset": name, "stage": method, "seconds": sec})
        out.regret += [{"seed": s, "dataset": name, "method": method, **r}
                       for r in kept.pop("regret", [])]  # fmt: skip
        weights = kept.pop("weights", None)
        if weights is not None and s == seed_list[0]:
            out.weights[(name, method)] = weights
        if s == seed_list[0]:
            for protocol, results in kept.items():
                out.trials[(name, method, protocol)] = results
    out.results = pd.DataFrame(rows, columns=COLUMNS)
    out.results["horizon"] = out.results["horizon"].astype(str)
    out.calibration = pd.DataFrame(calib)
    out.per_trial = pd.DataFrame(sums)
    # ---- the whole body (its own stages: networks, selection, methods)
    out.cold = dict(cold)
    for bname in body_names if body_methods else []:
        try:
            got = run_body(seed_list, body_methods, quick=quick, n_folds=n_folds,
                           dims=(N, int(horizon)), run=run, dataset=bname,
                           lead_ms_asked=lead_ms, lead_set=set_name,
                           keep_forecasts=out.body is None)  # fmt: skip
        except (DataNotFoundError, DataCorruptError) as exc:
            out.skipped[bname] = str(exc)
            log(f"skipped {bname}: {exc}")
            continue
        timing += got.timings
        out.cold.update({(set_name, bname, k): v for k, v in got.cold.items()})
        if out.body is None:
            out.body = got
        else:  # the figures keep the first whole-body set's forecasts
            out.body.rows += got.rows
            out.body.selection_rows += got.selection_rows
            out.body.timings += got.timings
    if body_names and not body_methods:
        log(f"skipped {', '.join(body_names)}: none of the whole-body methods "
            f"{list(BODY_METHODS)} was asked for")  # fmt: skip
    out.timings = pd.DataFrame(timing, columns=["seed", "dataset", "stage", "seconds"])
    # ---- the planning lead times (a second study on the data sets that have them)
    plan = [n for n in PLANNING_DATASETS if n in names + body_names and n not in out.skipped]
    plan_methods = [m for m in meths if m in PLANNING_METHODS or m in BODY_METHODS]
    plan_methods += body_extra if plan_methods and set(plan) & set(body_names) else []
    if planning_ms is not None and plan and plan_methods:
        log(f"planning lead times {[f'{v:g} ms' for v in planning_ms]} on {', '.join(plan)}")
        out.planning = evaluate(
            plan, plan_methods, ("causal",), quick=quick, jobs=jobs, seeds=seed_list,
            scheduler=scheduler, folds=folds, n_past=n_past, lead_ms=planning_ms,
            progress=progress, log=log, lead_set="planning",
        )  # fmt: skip
        out.timings = pd.concat(
            [out.timings, out.planning.timings.assign(stage=lambda d: "planning " + d.stage)],
            ignore_index=True,
        )
        for k, v in out.planning.cold.items():  # keyed as the planning study's
            out.cold[k if isinstance(k, tuple) else ("planning", k)] = v
    out.seconds = time.perf_counter() - t0
    if top:
        frames = {}
        for (s, name), (train, test) in sets.items():
            if s == seed_list[0]:
                frames[(name, "train")], frames[(name, "test")] = train.n_frames, test.n_frames
        record(out.timings.to_dict("records"), quick=quick, jobs=jobs, wall=out.seconds,
               cold=out.cold, frames=frames, body=body_names, lead_set=set_name)  # fmt: skip
        log(f"took {out.seconds:.0f} s in its stages (estimated: {format_minutes(guess)} for "
            "the whole run)")  # fmt: skip
        loaded_bodies.cache_clear()  # the sets' memory goes with the run
    return out
