"""Fit one method on your own trials, as ``nnrls evaluate`` fits it (``nnrls train``).

:func:`fit_method` runs the evaluation's stages on a training set alone: the networks
(the paper's and the selection's candidates, on all trials and on each fold), the
shared Kalman fits, the cross-validated selection, then the method itself. Every trial
given is a training trial; nothing is held out (score with ``nnrls evaluate --data``).

Examples
--------
>>> from nnrls.data import generate_ti
>>> pred = fit_method(generate_ti(trials_per_class=2, seed=0), "kalman-cv", quick=True,
...                   progress=False)
>>> pred.name, pred.horizon
('kalman-cv', 3)
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..data import TrajectorySet, prepare
from ..data.glitches import mark_glitches
from ..data.windows import Leads, lead_frames
from ..predictors import Predictor
from ..predictors.labels import fallback_of
from .estimate import CostBook, PlannedStage, estimate_seconds, format_minutes, record
from .methods import BACKEND, METHODS, ONLINE_SELECTED, SELECTED, SHARED_FITS, build_method
from .online_selection import select_online
from .plan import network_cached
from .runner import _candidate_task, _fit_task, _networks_task, run_tasks
from .selection import (
    CANDIDATES,
    PARTNERS,
    Selection,
    assemble_selection,
    cached_selection,
    choose_adaptation,
    fold_checks,
    fold_indices,
    grid_scores,
    save_selection,
)

__all__ = ["fit_method"]


def fit_method(
    train: TrajectorySet,
    method: str = "mix-cv",
    *,
    name: str | None = None,
    quick: bool = False,
    epochs: int | None = None,
    seed: int = 0,
    folds: int | None = None,
    n_past: int = 3,
    horizon: Leads = 3,
    jobs: int = 1,
    progress: bool = True,
    log: Any = None,
) -> Predictor:
    """`method` fitted on all of `train` (see the module); the selected settings, when
    the method has them, are in ``pred.selection``. `horizon` is M (lead times 1..M) or
    the lead times in frames. With `log` (``print``, say), the estimated time at the
    start and the time taken at the end (:mod:`~nnrls.evaluation.estimate`)."""
    t0 = time.perf_counter()
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {list(METHODS)}")
    leads = lead_frames(horizon)
    dims: tuple[int, Any] = (int(n_past), horizon if isinstance(horizon, int) else leads)
    if not METHODS[method].supports(int(n_past), leads):
        raise ValueError(
            f"{method} does not run with n_past={n_past} and lead times {list(leads)}"
        )
    train = prepare(mark_glitches(train))
    if len(train) < 2:
        raise ValueError(f"fitting needs at least 2 trials, got {len(train)}")
    label = name or train.name or "data"
    run: dict[str, Any] = {"jobs": jobs, "progress": progress}
    epochs = 5 if quick and epochs is None else epochs
    n_folds = folds if folds is not None else (2 if quick else 3)  # quick: 2 unless given
    selection: Selection | None = None
    cand_tasks: list[tuple[str, str, tuple[Any, ...]]] = []
    cached: tuple[str, Selection | None] = ("", None)
    # the MEKF, SGD and Adam rows' settings: made only for the methods that use them
    online = method in ONLINE_SELECTED
    make = ""  # what of the selection this fit makes: "" nothing, "all", "online"
    if method in SELECTED:
        path, sel = cached_selection(label, train, n_folds, quick, seed, dims, online=False)
        cached = (str(path), sel)
        make = "all" if sel is None else "online" if online and not sel.online else ""
        if sel is not None and sel.candidate != "paper":  # the chosen network, on all
            args = (label, sel.candidate, train, seed, epochs, "all", dims)
            cand_tasks.append((sel.candidate, "all", args))
        if make:  # the folds' networks (only the paper's for the online rows)
            for f, (fit_idx, _) in enumerate(fold_indices(train, n_folds)):
                fit = TrajectorySet([train[i] for i in fit_idx], train.name)
                for c in CANDIDATES if make == "all" else ("paper",):
                    args = (label, c, fit, seed, epochs, f"fold{f}", dims)
                    cand_tasks.append((c, f"fold{f}", args))
    wanted = sorted(
        {f for f in SHARED_FITS if f == method}
        | (set(PARTNERS) if method in SELECTED else set())
        | ({"kalman-cv"} if method.startswith("particle") else set())
    )
    cold = not network_cached((label, train, epochs, seed, dims)) or bool(make)
    stages = ["networks", *(f"fit {f}" for f in wanted), f"build {method}"]
    if method in SELECTED:
        stages += ["networks (selection)", *(["selection"] if make != "online" else [])]
        stages += ["selection (online)"] if online else []
    planned = [PlannedStage(label, st, cold, train.n_frames) for st in stages]
    book = CostBook.load()
    guess = estimate_seconds(planned, quick=quick, jobs=jobs, book=book, kind="fit")
    if log:
        where = "measured on this machine" if book.source != "reference" else "shipped with nnrls"
        said = format_minutes(guess) if math.isfinite(guess) else "unknown"
        basis = f"from stage costs {where}" if math.isfinite(guess) else "no stage costs " \
            "measured for a fit like this yet"  # fmt: skip
        log(f"estimated time: {said} ({'cold' if cold else 'cached'} networks, "
            f"--jobs {jobs}; {basis})")  # fmt: skip
    (nets, net_sec), *cands = run_tasks(
        _networks_or_candidates,
        [("paper", (label, train, epochs, seed, dims))]
        + [("candidate", t[2]) for t in cand_tasks],
        desc="networks",
        **run,
    )
    fold_nets: dict[tuple[str, int], Any] = {}
    for (c, tag, _), (net, _) in zip(cand_tasks, cands, strict=True):
        if tag == "all":
            nets.candidates[c] = net
        else:
            fold_nets[(c, int(tag[4:]))] = net
    nets.candidates["paper"] = nets.rls
    timing = [{"dataset": label, "stage": "networks", "seconds": net_sec}]
    timing += [{"dataset": label, "stage": "networks (selection)", "seconds": sec}
               for _, sec in cands]  # fmt: skip
    fit_out = run_tasks(
        _fit_task, [(f, train, quick, dims) for f in wanted], desc="shared fits", **run
    )
    fits = {f: value for f, (value, _) in zip(wanted, fit_out, strict=True)}
    timing += [{"dataset": label, "stage": f"fit {f}", "seconds": sec}
               for f, (_, sec) in zip(wanted, fit_out, strict=True)]  # fmt: skip
    if method in SELECTED:
        selection, sel_timing = _select(
            label, train, fold_nets, {p: fits[p] for p in PARTNERS}, n_folds, quick,
            cached[1], make, online, (seed, epochs, dims), nets.candidates, run,
        )  # fmt: skip
        timing += sel_timing
        if make:
            save_selection(Path(cached[0]), selection)
    t_build = time.perf_counter()
    pred = build_method(
        method, nets, train, seed=seed, quick=quick, fits=fits, selection=selection
    )
    timing.append({"dataset": label, "stage": f"build {method}",
                   "seconds": time.perf_counter() - t_build})  # fmt: skip
    wall = time.perf_counter() - t0
    record(timing, quick=quick, jobs=jobs, wall=wall, cold={label: cold}, kind="fit",
           frames={(label, "train"): train.n_frames, (label, "test"): train.n_frames})  # fmt: skip
    if log:
        log(f"fitted in {wall:.0f} s (estimated: {said})")
    pred.selection = selection  # type: ignore[attr-defined]
    names = train.label_names
    pred.set_labels(
        {lab: names.get(lab, "") for lab in train.label_counts()},
        fallback_of(tr.label for tr in train),
    )
    return pred


def _networks_or_candidates(kind: str, args: tuple[Any, ...]) -> Any:
    return _networks_task(*args) if kind == "paper" else _candidate_task(*args)


def _select(
    label: str,
    train: TrajectorySet,
    fold_nets: dict[tuple[str, int], Any],
    kalman: dict[str, Any],
    n_folds: int,
    quick: bool,
    cached: Selection | None,
    make: str,
    online: bool,
    net_args: tuple[int, int | None, Any],
    candidates: dict[str, Any],
    run: dict[str, Any],
) -> tuple[Selection, list[dict[str, Any]]]:
    """The selection of a fit: the cached one, or made (`make` "all") as
    :func:`~nnrls.evaluation.selection.select` makes it, its steps as parallel tasks:
    the grid of every candidate and fold, then every fold's checks beside the chosen
    candidate's network on all trials (into `candidates`) and, when `online` (the
    method uses them), the MEKF, SGD and Adam rows' settings (`make` "online": only
    those, for a cached selection made without them). Also the timing rows."""
    folds = fold_indices(train, n_folds)
    timing: list[dict[str, Any]] = []
    cand = cached.candidate if cached is not None else ""
    if make == "all":
        keys = [(c, f) for c in CANDIDATES for f in range(len(folds))]
        grid = run_tasks(_step, [("grid", (train, fold_nets, c, f, n_folds, quick, BACKEND))
                                 for c, f in keys], desc="selection (grid)", **run)  # fmt: skip
        scores = {k: v for k, (v, _) in zip(keys, grid, strict=True)}
        cand, adapt, rows = choose_adaptation(label, scores, quick)
        timing += [{"dataset": label, "stage": "selection", "seconds": sec} for _, sec in grid]
    tasks: list[tuple[str, tuple[Any, ...]]] = []
    if make == "all":
        tasks += [("checks", (train, fold_nets, kalman, cand, adapt, f, n_folds, quick,
                              BACKEND)) for f in range(len(folds))]  # fmt: skip
    if make and cand != "paper" and cand not in candidates:
        seed, epochs, dims = net_args
        tasks.append(("network", (label, cand, train, seed, epochs, "all", dims)))
    if make and online:
        paper = {f: fold_nets[("paper", f)] for f in range(len(folds))}
        tasks.append(("online", (label, train, paper, folds, quick)))
    out = run_tasks(_step, tasks, desc="selection", **run) if tasks else []
    done: dict[str, list[Any]] = {"checks": [], "network": [], "online": []}
    for (kind, _), (value, sec) in zip(tasks, out, strict=True):
        stage = {"checks": "selection", "network": "networks (selection)",
                 "online": "selection (online)"}[kind]  # fmt: skip
        timing.append({"dataset": label, "stage": stage, "seconds": sec})
        done[kind].append(value)
    if done["network"]:
        candidates[cand] = done["network"][0]
    selection = cached
    if make == "all":
        n_leads = kalman[PARTNERS[0]].n_leads
        selection = assemble_selection(label, cand, adapt, rows, done["checks"], n_leads)
    if selection is None:
        raise RuntimeError("a fit needs a selection: cached or made")
    for choices, online_rows in done["online"]:
        selection = replace(selection, rows=selection.rows + tuple(online_rows), online=choices)
    return selection, timing


def _step(kind: str, args: tuple[Any, ...]) -> Any:
    """One task of a fit's selection (:func:`_select`)."""
    if kind == "grid":
        return grid_scores(*args)
    if kind == "checks":
        return fold_checks(*args)
    if kind == "network":
        return _candidate_task(*args)
    return select_online(*args)
