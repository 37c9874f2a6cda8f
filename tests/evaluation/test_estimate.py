"""The time estimate: measured stage costs in a book, spread over the workers."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from nnrls.evaluation.estimate import (
    CostBook,
    PlannedStage,
    add_overhead,
    estimate_seconds,
    format_minutes,
    phase_of,
    record,
    wall_seconds,
)


def test_a_phase_takes_its_task_seconds_over_the_workers_or_its_longest_task() -> None:
    # 10 tasks of 1 s on 2 workers: 5 s; one task of 8 s cannot be split
    assert wall_seconds([("a", 10.0, 10, 1.0)], 2, 0.0) == pytest.approx(5.0)
    assert wall_seconds([("a", 8.0, 1, 8.0)], 2, 0.0) == pytest.approx(8.0)
    # phases add up, and so does the overhead
    rows = [("a", 10.0, 10, 1.0), ("b", 4.0, 2, 3.0)]
    assert wall_seconds(rows, 2, 7.0) == pytest.approx(5.0 + 3.0 + 7.0)
    assert wall_seconds(rows, 1, 0.0) == pytest.approx(14.0)


def test_stages_fall_in_their_phases() -> None:
    body = ("cmu-body",)
    assert phase_of("ti", "networks (selection)", body) == "sets networks"
    assert phase_of("ti", "fit kalman-cv", body) == "sets fits"
    assert phase_of("ti", "selection (online)", body) == "sets selection"
    assert phase_of("ti", "mix-cv", body) == "sets methods"
    assert phase_of("cmu-body", "simlpe networks", body) == "cmu-body networks"
    assert phase_of("kinect", "planning mix-cv", body) == "planning sets methods"


def test_a_recorded_run_is_estimated_from_its_own_costs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    timings = [
        {"seed": 0, "dataset": "ti", "stage": "networks", "seconds": 6.0},
        *({"seed": 0, "dataset": "ti", "stage": "networks (selection)", "seconds": 1.0}
          for _ in range(8)),
        {"seed": 0, "dataset": "ti", "stage": "selection", "seconds": 12.0},
        {"seed": 0, "dataset": "ti", "stage": "mix-cv", "seconds": 3.0},
        {"seed": 0, "dataset": "ti", "stage": "planning mix-cv", "seconds": 5.0},
    ]  # fmt: skip
    frames = {("ti", "train"): 1000, ("ti", "test"): 250}
    # wall 40 s on 2 workers; the phases explain 27 s: the networks max(14 / 2, 6) = 7,
    # the selection 12, the methods 3 and the planning methods 5
    path = record(timings, quick=True, jobs=2, wall=40.0, cold={"ti": True}, frames=frames)
    assert path == tmp_path / "costs.csv"
    book = CostBook.load()
    assert book.source == str(path)
    assert book.overhead(True) == pytest.approx(13.0)
    assert book.overhead(True, n_sets=3) == pytest.approx(39.0)  # one data set measured
    planned = [
        PlannedStage("ti", "networks", True, 1000),
        PlannedStage("ti", "networks (selection)", True, 1000),
        PlannedStage("ti", "selection", True, 1000),
        PlannedStage("ti", "mix-cv", True, 250),
        PlannedStage("ti", "mix-cv", True, 0, "planning"),
    ]
    assert estimate_seconds(planned, quick=True, jobs=2) == pytest.approx(40.0)
    # a data set never measured: the stages' rates per frame, times its frames
    mine = [PlannedStage("mine", "selection", True, 3000)]
    got = book.seconds(True, mine[0])
    assert got is not None
    sec, tasks, longest = got
    assert sec == pytest.approx(36.0) and longest == pytest.approx(36.0) and tasks == 1
    # a method costs the same whether the networks were cached or not
    assert book.seconds(True, PlannedStage("ti", "mix-cv", False, 250)) == (3.0, 1, 3.0)
    # a cached stage never measured warm: nothing to go by, but it only loads a file
    warm = PlannedStage("ti", "selection", False, 1000)
    assert book.seconds(True, warm) is None
    assert estimate_seconds([warm], quick=True, jobs=2) == pytest.approx(13.0)
    # a stage that does work and was never measured: the estimate is unknown
    full = [PlannedStage("ti", "networks", True, 1000)]
    assert math.isnan(estimate_seconds(full, quick=False, jobs=2))


def test_the_shipped_book_is_used_before_anything_is_measured(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    book = CostBook.load()
    assert book.source == "reference"
    assert book.rows, "the package ships measured stage costs"
    assert all(sec >= 0 for sec, *_ in book.rows.values())


def test_minutes_read_as_a_person_says_them() -> None:
    assert format_minutes(42.0) == "about 40 s"
    assert format_minutes(400.0) == "about 7 min"
    assert format_minutes(float("nan")).startswith("unknown")


def test_a_warm_run_is_estimated_with_a_warm_runs_overhead(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A cold run's overhead (the phase model's shortfall where networks and selections
    are made: a full cold run explained 3,612 of 4,103 s) is not a warm run's."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    frames = {("ti", "train"): 1000, ("ti", "test"): 250}
    cold_t = [{"seed": 0, "dataset": "ti", "stage": "selection", "seconds": 12.0},
              {"seed": 0, "dataset": "ti", "stage": "mix-cv", "seconds": 3.0}]  # fmt: skip
    record(cold_t, quick=False, jobs=2, wall=40.0, cold={"ti": True}, frames=frames)
    warm_t = [{"seed": 0, "dataset": "ti", "stage": "mix-cv", "seconds": 3.0}]
    record(warm_t, quick=False, jobs=2, wall=5.0, cold={"ti": False}, frames=frames)
    add_overhead(quick=False, seconds=1.0)  # the reports of the last (warm) run
    book = CostBook.load()
    assert book.overhead(False, cold=True) == pytest.approx(25.0)  # 40 - (12 + 3)
    assert book.overhead(False, cold=False) == pytest.approx(3.0)  # 5 - 3, + 1
    warm = [PlannedStage("ti", "selection", False, 1000), PlannedStage("ti", "mix-cv", False, 250)]
    assert estimate_seconds(warm, quick=False, jobs=2) == pytest.approx(6.0)
    cold = [PlannedStage("ti", "selection", True, 1000), PlannedStage("ti", "mix-cv", True, 250)]
    assert estimate_seconds(cold, quick=False, jobs=2) == pytest.approx(40.0)


def test_a_fit_keeps_its_own_overhead(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``nnrls train --data`` records its overhead apart: an evaluation's estimate is the
    same after a fit, and a fit is estimated with a fit's overhead (an evaluation's
    until one was measured)."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    frames = {("ti", "train"): 1000, ("ti", "test"): 250}
    ev = [{"seed": 0, "dataset": "ti", "stage": "selection", "seconds": 12.0}]
    record(ev, quick=False, jobs=2, wall=40.0, cold={"ti": True}, frames=frames)
    plan = [PlannedStage("ti", "selection", True, 1000)]
    before = estimate_seconds(plan, quick=False, jobs=2)
    assert estimate_seconds(plan, quick=False, jobs=2, kind="fit") == pytest.approx(before)
    fit = [{"seed": 0, "dataset": "mine", "stage": "selection", "seconds": 10.0}]
    fr = {("mine", "train"): 800, ("mine", "test"): 800}
    record(fit, quick=False, jobs=2, wall=11.0, cold={"mine": True}, frames=fr, kind="fit")
    assert estimate_seconds(plan, quick=False, jobs=2) == pytest.approx(before)  # 12 + 28
    assert estimate_seconds(plan, quick=False, jobs=2, kind="fit") == pytest.approx(13.0)
