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

from ..conftest import require_data_dir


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


def test_a_warm_whole_body_run_is_booked_warm(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A whole-body stage is booked as its own work was: the body network's selection
    read from the cache is a warm row, siMLPe's made in the same run a cold one, and the
    cold costs measured before stay (a warm run used to overwrite them, as the whole body
    was always booked cold)."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    row = {"seed": 0, "dataset": "bandai-body"}
    cold_run = [{**row, "stage": "networks", "seconds": 130.0},
                {**row, "stage": "selection", "seconds": 380.0}]  # fmt: skip
    record(cold_run, quick=False, jobs=2, wall=600.0, frames={}, body=["bandai-body"],
           cold={("horizon", "bandai-body", k): True for k in ("body", "networks")})  # fmt: skip
    warm_run = [{**row, "stage": "networks", "seconds": 0.9},
                {**row, "stage": "simlpe selection", "seconds": 140.0}]  # fmt: skip
    cold = {("horizon", "bandai-body", k): k == "simlpe" for k in ("body", "networks", "simlpe")}
    record(warm_run, quick=False, jobs=2, wall=200.0, frames={}, body=["bandai-body"], cold=cold)
    book = CostBook.load()
    assert book.rows[(False, "horizon", "bandai-body", "networks", True)][0] == 130.0
    assert book.rows[(False, "horizon", "bandai-body", "networks", False)][0] == 0.9
    assert (False, "horizon", "bandai-body", "simlpe selection", True) in book.rows
    assert (False, "horizon", "bandai-body", "simlpe selection", False) not in book.rows
    plan = [PlannedStage("bandai-body", "networks", False, 0)]
    assert estimate_seconds(plan, quick=False, jobs=1, body=["bandai-body"]) < 130.0


def test_the_estimate_knows_whether_a_whole_body_selection_is_cached(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """:func:`body_cold` reads the cache as :func:`run_body` will: cold until the body
    network's (and siMLPe's) selection files of these trials exist."""
    from nnrls.evaluation.body import body_cold, load_body, selection_path, stage_kind
    from nnrls.evaluation.body_selection import BodySelection
    from nnrls.evaluation.body_simlpe import selection_path as simlpe_path
    from nnrls.evaluation.selection import Adaptation

    require_data_dir()
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    meths = ["rls-paa-cv", "simlpe-rls"]

    def cold_of(lead_ms: list[float] | None = None) -> dict[str, bool]:
        return body_cold("cmu-body", (0,), meths, quick=True, n_folds=2, dims=(3, 3),
                         lead_ms_asked=lead_ms)  # fmt: skip

    assert cold_of() == {"body": True, "simlpe": True, "networks": True}
    train = load_body(0, True, "cmu-body")[0]
    stored = BodySelection(Adaptation(0.0, 1.0, "trial"), (1.0, 1.0, 1.0), ()).to_json()
    for path in (selection_path(train, 2, True, 0, (3, 3)), simlpe_path(train, 2, True, 0, 3)):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("{}")  # unreadable: made again, so still cold
        assert cold_of()["body" if path.name.startswith("cmu") else "simlpe"]
        path.write_text(stored)
    assert cold_of() == {"body": False, "simlpe": False, "networks": True}  # none trained
    assert cold_of([100, 250])["body"]  # other lead times: another selection
    assert [stage_kind(st) for st in ("networks", "planning simlpe networks", "selection")] == [
        "networks", "simlpe", "body"]  # fmt: skip
