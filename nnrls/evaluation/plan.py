"""The stages a run will make, for its time estimate (:mod:`.estimate`): the one-joint
data sets' stages from the run's own plan, and those of the sets loaded later in the run
(the whole body, the planning study) as the cost book knows them."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ..data import TrajectorySet
from ..data.windows import lead_frames
from .estimate import CACHED_STAGES, CostBook, PlannedStage

__all__ = ["book_stages", "network_cached", "planned_stages"]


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
) -> list[PlannedStage]:
    """The stages of the one-joint data sets (per seed) that the run will make."""
    out = []
    for key in keys:
        name = key[1]
        train, test = sets[key]
        c = cold[name]
        stages = ["networks", *(f"fit {f}" for f in fits)]
        if wants_cv:
            stages += ["networks (selection)", "selection", "selection (online)"]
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
