"""The time an evaluation (or a fit) will take, from the measured costs of its stages.

Every run of ``nnrls evaluate`` and ``nnrls train`` records what each of its stages
took (``timings.csv``: task seconds per data set and stage, with whether the data set's
networks and selection had to be made, ``cold``) in a cost book in the cache
(``$NNRLS_CACHE/costs.csv``, :func:`record`). The estimate printed at the start of the
next run (:func:`estimate_seconds`) adds up, for the stages it will run:

* a built-in data set's stage: its last measured seconds (same data set, quick or not,
  lead set, cold or warm);
* a stage never measured on that data set (your own data, say): the median rate in
  seconds per frame of that stage over the data sets measured, times the frames (the
  training frames for networks, fits and selections, the test frames for the methods);

then spreads each phase (networks, fits, selection, methods; the whole body and the
planning lead times each in their own phases) over the workers, at least its longest
task, and adds the measured overhead of a run (data loading, reports, figures, and what
the phase model misses) per data set, times the data sets of this run: that of the last
cold run for a run that makes networks or selections, of the last warm run otherwise. Before
this machine has measured anything, the book shipped with the package is used
(``reference_costs.csv``: measured on a 2-core machine with ``benchmarks/
bench_evaluate.py --write-costs``); the first run then replaces it by measurements made
here. When a run ends, the time it took is logged beside its estimate.
"""

from __future__ import annotations

import csv
import io
import math
import os
import statistics
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ..data.directory import cache_dir

__all__ = [
    "CACHED_STAGES",
    "CostBook",
    "PlannedStage",
    "add_overhead",
    "estimate_seconds",
    "format_minutes",
    "merge_books",
    "phase_of",
    "record",
    "stage_kind",
    "wall_seconds",
]

#: Stages whose work is cached (networks, selections): cheap when the data set is warm.
CACHED_STAGES = (
    "networks",
    "networks (selection)",
    "selection",
    "selection (online)",
    "simlpe networks",
    "simlpe selection",
)
FIELDS = ("quick", "lead_set", "dataset", "stage", "cold", "seconds", "tasks", "longest",
          "frames")  # fmt: skip


@dataclass(frozen=True)
class PlannedStage:
    """One stage of one data set that a run will make."""

    dataset: str
    stage: str
    cold: bool
    frames: int
    lead_set: str = "horizon"


@dataclass
class CostBook:
    """Measured stage costs: ``(quick, lead_set, dataset, stage, cold) -> (seconds,
    tasks, longest task, frames)`` and the overhead of a run per quick mode."""

    rows: dict[tuple[bool, str, str, str, bool], tuple[float, int, float, int]]
    source: str

    @classmethod
    def load(cls) -> CostBook:
        """This machine's book (the cache's), else the one shipped with the package."""
        path = cache_dir() / "costs.csv"
        if path.is_file():
            try:
                return cls(_parse(path.read_text()), str(path))
            except (ValueError, KeyError):
                pass  # an unreadable book is replaced at the end of the run
        text = resources.files("nnrls.evaluation").joinpath("reference_costs.csv").read_text()
        return cls(_parse(text), "reference")

    def seconds(self, quick: bool, s: PlannedStage) -> tuple[float, int, float] | None:
        """(task seconds, tasks, longest task) of stage `s`, measured or by rate (None:
        nothing measured to go by)."""
        key = (quick, s.lead_set, s.dataset, s.stage, s.cold)
        hit = self.rows.get(key)
        if hit is None and s.stage not in CACHED_STAGES:  # a method costs the same warm
            hit = self.rows.get((quick, s.lead_set, s.dataset, s.stage, not s.cold))
        if hit is not None:
            sec, tasks, longest, frames = hit
            scale = s.frames / frames if frames and s.frames else 1.0
            return sec * scale, tasks, longest * scale
        rates = [
            (sec / frames, tasks, longest / frames)
            for (q, ls, _, st, c), (sec, tasks, longest, frames) in self.rows.items()
            if q == quick and st == s.stage and c == s.cold and frames > 0
            and ls == s.lead_set
        ]  # fmt: skip
        if not rates:
            return None
        rate = statistics.median(r[0] for r in rates)
        tasks = int(statistics.median(r[1] for r in rates))
        longest = statistics.median(r[2] for r in rates)
        return rate * s.frames, tasks, longest * s.frames

    def overhead(
        self, quick: bool, n_sets: int | None = None, cold: bool = True, kind: str = "*"
    ) -> float:
        """The measured seconds of a run outside what its phases explain (loading the
        data, reports, figures, and the phase model's shortfall: larger when networks
        and selections are made), of the last measured run that was cold (or warm, as
        `cold` says; the other if none), or scaled to a run of `n_sets` data sets (the
        book keeps how many data sets the measured run had). `kind` ``"fit"``: of
        ``nnrls train --data`` (an evaluation's when no fit was measured)."""
        keys = [(quick, k, "*", "overhead", c) for k in dict.fromkeys((kind, "*"))
                for c in (cold, not cold)]  # fmt: skip
        hit = next((self.rows[k] for k in keys if k in self.rows), None)
        if hit is None:
            return 0.0
        return hit[0] if n_sets is None else hit[0] / max(1, hit[1]) * n_sets


def _parse(text: str) -> dict[tuple[bool, str, str, str, bool], tuple[float, int, float, int]]:
    out = {}
    for r in csv.DictReader(io.StringIO(text)):
        key = (r["quick"] == "True", r["lead_set"], r["dataset"], r["stage"], r["cold"] == "True")
        out[key] = (float(r["seconds"]), int(r["tasks"]), float(r["longest"]), int(r["frames"]))
    return out


def phase_of(dataset: str, stage: str, body: Iterable[str]) -> str:
    """The phase a stage runs in (the stages of one phase run in parallel)."""
    prefix = "planning " if stage.startswith("planning ") else ""
    base = stage.removeprefix("planning ")
    kind = (  # siMLPe's networks and selection share the whole-body phases
        "networks" if base in ("networks", "networks (selection)", "simlpe networks")
        else "fits" if base.startswith("fit ")
        else "selection" if base in ("selection", "selection (online)", "simlpe selection")
        else "methods"
    )  # fmt: skip
    where = dataset if dataset in set(body) else "sets"
    return f"{prefix}{where} {kind}"


def wall_seconds(
    stages: Sequence[tuple[str, float, int, float]], jobs: int, overhead: float
) -> float:
    """Wall seconds of `stages` (phase, task seconds, tasks, longest task) on `jobs`
    workers: per phase the larger of its task seconds over the workers it can use and
    its longest task, plus `overhead`."""
    total: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
    for phase, sec, tasks, longest in stages:
        t = total[phase]
        t[0] += sec
        t[1] += tasks
        t[2] = max(t[2], longest)
    wall = overhead
    for sec, n_tasks, longest in total.values():
        workers = max(1, min(jobs, int(n_tasks) or 1))
        wall += max(sec / workers, longest)
    return wall


def estimate_seconds(
    planned: Sequence[PlannedStage],
    *,
    quick: bool,
    jobs: int,
    body: Iterable[str] = (),
    book: CostBook | None = None,
    kind: str = "*",
) -> float:
    """The wall seconds of a run of the `planned` stages on `jobs` workers; NaN when a
    stage that does work has no measured cost to go by (a cached stage of a warm data
    set that was never measured warm costs nothing: it loads a file). `kind`: whose
    overhead (:meth:`CostBook.overhead`)."""
    book = book or CostBook.load()
    body = tuple(body)
    rows = []
    for s in planned:
        got = book.seconds(quick, s)
        if got is None:
            if s.cold or s.stage not in CACHED_STAGES:
                return float("nan")
            got = (0.0, 0, 0.0)
        sec, tasks, longest = got
        stage = s.stage if s.lead_set != "planning" else f"planning {s.stage}"
        rows.append((phase_of(s.dataset, stage, body), sec, tasks, longest))
    n_sets = len({s.dataset for s in planned})
    cold = any(s.cold for s in planned)
    return wall_seconds(rows, jobs, book.overhead(quick, n_sets, cold, kind))


def record(
    timings: Iterable[dict[Any, Any]],
    *,
    quick: bool,
    jobs: int,
    wall: float,
    cold: Mapping[Any, bool],
    frames: dict[tuple[str, str], int],
    body: Iterable[str] = (),
    lead_set: str = "horizon",
    path: Path | None = None,
    kind: str = "*",
) -> Path | None:
    """Add a finished run's stage costs to this machine's book (the cache's
    ``costs.csv``; the run's own rows replace older ones of the same key).

    `timings` are the run's rows (dataset, stage, seconds, seed); `cold` says per data
    set whether its networks and selection were made (keys: the data set, or more
    particular ones that win: ``(lead_set, data set)`` and ``(lead_set, data set, kind)``
    with the kind of :func:`stage_kind`); `frames` gives per (data set,
    ``"train"`` or ``"test"``) the frames per seed. The overhead is the wall time the
    phases do not explain; it is kept per `kind` (``"*"`` an evaluation's, ``"fit"`` one
    of ``nnrls train --data``, so that a fit leaves an evaluation's estimate as it was).
    Returns the book's path, or None when the cache is not writable (the estimate then
    keeps the older book)."""
    body = tuple(body)
    per: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    seeds: dict[tuple[str, str, str], set[object]] = defaultdict(set)
    for t in timings:
        stage = str(t["stage"])
        ls = "planning" if stage.startswith("planning ") else lead_set
        key = (ls, str(t["dataset"]), stage.removeprefix("planning "))
        per[key].append(float(t["seconds"]))
        seeds[key].add(t.get("seed"))
    book = CostBook.load()
    rows = dict(book.rows) if book.source != "reference" else {}
    phases = []
    for (ls, dataset, stage), secs in per.items():
        n_seeds = max(1, len(seeds[(ls, dataset, stage)]))
        basis = "train" if stage in CACHED_STAGES or stage.startswith("fit ") else "test"
        f = frames.get((dataset, basis), 0)
        c = cold.get(
            (ls, dataset, stage_kind(stage)), cold.get((ls, dataset), cold.get(dataset, True))
        )
        rows[(quick, ls, dataset, stage, c)] = (
            sum(secs) / n_seeds, max(1, len(secs) // n_seeds), max(secs), f
        )  # fmt: skip
        shown = stage if ls != "planning" else f"planning {stage}"
        phases.append((phase_of(dataset, shown, body), sum(secs), len(secs), max(secs)))
    over = max(0.0, wall - wall_seconds(phases, jobs, 0.0))
    n_sets = max(1, len({str(t["dataset"]) for t in timings}))  # what the overhead covers
    run_cold = any(cold.values()) if cold else True  # a cold run's, or a warm run's
    rows[(quick, kind, "*", "overhead", run_cold)] = (over, n_sets, over, 0)  # an
    if kind == "*":  # evaluation's ("*") or a fit's ("fit": an evaluation's is kept)
        rows[(quick, "*", "*", "last run", True)] = (float(run_cold), 1, 0.0, 0)
    target = path or cache_dir() / "costs.csv"
    try:
        _write(target, rows)
    except OSError:
        return None
    return target


def format_minutes(seconds: float) -> str:
    """``"about 40 s"``, ``"about 7 min"``; ``"unknown"`` for NaN."""
    if not math.isfinite(seconds):
        return "unknown"
    if seconds < 90:
        return f"about {max(5, round(seconds / 5) * 5)} s"
    return f"about {round(seconds / 60)} min"


def add_overhead(*, quick: bool, seconds: float, path: Path | None = None) -> None:
    """Add `seconds` of work after the run's stages (``nnrls evaluate`` writing its
    reports and figures) to the overhead of the last run in this machine's book."""
    target = path or cache_dir() / "costs.csv"
    if not target.is_file():
        return
    try:
        rows = _parse(target.read_text())
        last = rows.get((quick, "*", "*", "last run", True), (1.0, 1, 0.0, 0))
        key = (quick, "*", "*", "overhead", bool(last[0]))  # the last run's
        old = rows.get(key, (0.0, 1, 0.0, 0))
        sec = old[0] + max(0.0, float(seconds))
        rows[key] = (sec, old[1], sec, 0)
        _write(target, rows)
    except (OSError, ValueError, KeyError):
        return  # the book is a help, never a reason to fail a finished run


def merge_books(target: Path, *sources: Path) -> None:
    """Merge the rows of the books `sources` into `target` (later rows win); used by
    ``benchmarks/bench_evaluate.py --write-costs`` to make the shipped book."""
    rows = _parse(target.read_text()) if target.is_file() else {}
    for src in sources:
        rows.update(_parse(src.read_text()))
    _write(target, rows)


def _write(
    target: Path, rows: dict[tuple[bool, str, str, str, bool], tuple[float, int, float, int]]
) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FIELDS)
    for (q, ls, d, st, c), (sec, tasks, longest, f) in sorted(rows.items(), key=str):
        w.writerow([q, ls, d, st, c, f"{sec:.3f}", tasks, f"{longest:.3f}", f])
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(buf.getvalue())
    tmp.replace(target)


def stage_kind(stage: str) -> str:
    """Which cached work a whole-body stage belongs to: ``"networks"`` (the body
    network's), ``"simlpe"`` (siMLPe's networks and selection) or ``"body"``."""
    st = stage.removeprefix("planning ")
    return "simlpe" if st.startswith("simlpe") else "networks" if st == "networks" else "body"
