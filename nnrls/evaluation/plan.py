"""The stages a run will make, for its time estimate (:mod:`.estimate`): the one-joint
data sets' stages from the run's own plan, and those of the sets loaded later in the run
(the whole body, the planning study) as the cost book knows them."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from ..data import TrajectorySet
from ..data.windows import lead_frames
from .estimate import CACHED_STAGES, CostBook, PlannedStage, stage_kind

__all__ = [
    "body_stages",
    "book_stages",
    "count_of",
    "estimate_line",
    "network_cached",
    "planned_stages",
    "planning_cold",
]


def network_cached(task: tuple[Any, ...]) -> bool:
    """Whether the paper's network of a network task is in the cache."""
    from ..data import make_windows
    from ..training import PAPER_CONFIG, TrainConfig, cache_path

    name, train, epochs, seed, (N, M) = task
    w = make_windows(train, N, M, smooth=False)
    cfg = TrainConfig(seed=seed, epochs=epochs or PAPER_CONFIG.epochs, n_past=N,
                      leads=lead_frames(M))  # fmt: skip
    return cache_path(w.S, w.X, cfg, name=f"{name}-rls").is_file()


def planned_stages(
    keys: list[tuple[int, str]],
    sets: dict[tuple[int, str], tuple[TrajectorySet, TrajectorySet]],
    cold: dict[str, bool],
    meths_of: dict[tuple[int, str], list[str]],
    fits: list[str],
    wants_cv: bool,
    lead_set: str,
    online: bool = True,
) -> list[PlannedStage]:
    """The stages of the one-joint data sets (per seed) that the run will make (`online`:
    with the MEKF, SGD and Adam settings)."""
    out = []
    for key in keys:
        name = key[1]
        train, test = sets[key]
        c = cold[name]
        stages = ["networks", *(f"fit {f}" for f in fits)]
        if wants_cv:
            stages += ["networks (selection)", "selection"]
            stages += ["selection (online)"] if online else []
        out += [PlannedStage(name, st, c, train.n_frames, lead_set) for st in stages]
        out += [PlannedStage(name, m, c, test.n_frames, lead_set) for m in meths_of[key]]
    return out


def book_stages(
    names: Sequence[str],
    seeds: Sequence[int],
    cold: bool | Callable[[str, str], bool],
    meths: Sequence[str],
    lead_set: str,
) -> list[PlannedStage]:
    """The stages of built-in sets that are loaded later in the run (the whole body, the
    planning study), as the cost book knows them: each stage measured there that the
    run will make (its networks and selections, fits, the methods asked for). `cold`:
    whether the run makes the cached work, for every stage, or per (data set, stage)."""
    book = CostBook.load()
    out = []
    for name in names:
        known = sorted({k[3] for k in book.rows if k[1] == lead_set and k[2] == name})
        if not known:  # never measured at these lead times: the estimate says "unknown"
            out.append(PlannedStage(name, "(not measured)", True, 0, lead_set))
        for st in known:
            if st in CACHED_STAGES or st.startswith("fit ") or st in meths:
                c = cold(name, st) if callable(cold) else cold
                out += [PlannedStage(name, st, c, 0, lead_set) for _ in seeds]
    return out


def planning_cold(
    keys: list[tuple[int, str]], sets: dict[tuple[int, str], tuple[TrajectorySet, Any]],
    fps: dict[tuple[int, str], float | None], planning_ms: Sequence[float], n_past: int,
    epochs: int | None, n_folds: int, quick: bool, wants_cv: bool,
) -> dict[str, bool]:  # fmt: skip
    """Per one-joint data set of the planning study: whether its networks or selection
    at the planning lead times are still to make (for the time estimate)."""
    from ..data.windows import leads_from_ms
    from .results import PLANNING_DATASETS
    from .selection import cached_selection

    out: dict[str, bool] = {}
    for key in keys:
        s, name = key
        rate = fps.get(key)
        if name not in PLANNING_DATASETS or rate is None:
            continue
        train = sets[key][0]
        dims = (n_past, leads_from_ms(planning_ms, rate))
        made = not network_cached((name, train, epochs, s, dims))
        if wants_cv:
            made |= cached_selection(name, train, n_folds, quick, s, dims, online=False)[1] is None
        out[name] = out.get(name, False) or made
    return out


def body_stages(
    names: Sequence[str], seeds: Sequence[int], body_methods: list[str], meths: Sequence[str],
    lead_set: str, *, quick: bool, n_folds: int, dims: tuple[int, Any], lead_ms_asked: Any,
    one_joint_cold: Callable[[str], bool] | None = None, bodies: Sequence[str] | None = None,
) -> list[PlannedStage]:  # fmt: skip
    """:func:`book_stages` of `names` with each whole-body set's stages cold as
    :func:`~nnrls.evaluation.body.body_cold` finds them (for `body_methods` at
    `lead_ms_asked`). `bodies`: which of `names` are whole-body sets (default all); the
    others are one-joint sets, cold as `one_joint_cold` says (default cold)."""
    from .body import body_cold

    whole = list(names if bodies is None else bodies)
    flags = {b: body_cold(b, tuple(seeds), body_methods, quick=quick, n_folds=n_folds,
                          dims=dims, lead_ms_asked=lead_ms_asked)
             for b in names if b in whole}  # fmt: skip

    def cold(name: str, stage: str) -> bool:
        if name in flags:
            return flags[name][stage_kind(stage)]
        return True if one_joint_cold is None else one_joint_cold(name)

    return book_stages(names, seeds, cold, meths, lead_set)


def estimate_line(
    planned: list[PlannedStage], cold: dict[str, bool], *, quick: bool, jobs: int,
    body: Sequence[str],
) -> tuple[float, str]:  # fmt: skip
    """The run's time estimate in seconds (``inf`` if the cost book lacks a stage) and
    the line that states it, with how many one-joint sets make their networks."""
    from .estimate import estimate_seconds, format_minutes

    book = CostBook.load()
    guess = estimate_seconds(planned, quick=quick, jobs=jobs, body=body, book=book)
    where = "shipped with nnrls" if book.source == "reference" else "measured on this machine"
    known = math.isfinite(guess)
    basis = f"from stage costs {where}" if known else "no stage costs measured for a run " \
        "like this yet"  # fmt: skip
    made = f"networks and selections to make for {sum(cold.values())} of " \
        f"{count_of(len(cold), 'one-joint data set')}, " if cold else ""  # fmt: skip
    stages = count_of(len(planned), "stage")
    return guess, (f"estimated time: {format_minutes(guess) if known else 'unknown'} "
                   f"({made}{stages}, --jobs {jobs}; {basis})")  # fmt: skip


def count_of(count: int, word: str) -> str:
    """A count with its word, plural unless one.

    Examples
    --------
    >>> count_of(1, "network"), count_of(2, "network")
    ('1 network', '2 networks')
    """
    return f"{count} {word}" + ("" if count == 1 else "s")
