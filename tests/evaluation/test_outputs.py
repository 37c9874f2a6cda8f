"""Outputs are written atomically with a manifest; cached models are checked."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from nnrls.evaluation import EvaluationResult, evaluate
from nnrls.evaluation import report as rep
from nnrls.evaluation.report import MANIFEST, REPORT_FILES, write_reports
from nnrls.features import MLPFeatureMap
from nnrls.training import TrainConfig, train_cached

from ..conftest import require_data_dir


@pytest.fixture(scope="module")
def small_result(tmp_path_factory: pytest.TempPathFactory) -> EvaluationResult:
    mp = pytest.MonkeyPatch()
    mp.setenv("NNRLS_CACHE", str(tmp_path_factory.mktemp("cache")))
    try:
        return evaluate(["ti"], ["const-velocity"], ["causal"], quick=True, progress=False)
    finally:
        mp.undo()


def fake_figures(names: list[str]) -> Callable[[Path], list[Path]]:
    def draw(folder: Path) -> list[Path]:
        folder.mkdir(parents=True, exist_ok=True)
        out = []
        for n in names:
            (folder / n).write_text("png")
            out.append(folder / n)
        return out

    return draw


def test_reports_come_with_a_manifest_and_stale_files_go(
    small_result: EvaluationResult, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    write_reports(
        small_result,
        out,
        figures=fake_figures(["a.png", "b.png"]),
        manifest={"seed": 3},
    )
    man = json.loads((out / MANIFEST).read_text())
    assert man["seed"] == 3 and set(man["files"]) == {
        # no whole-body set, planning study or aggregation ran: none of their tables
        *(set(REPORT_FILES) - {"body.csv", "planning.csv", "regret.csv"}),
        "figures/a.png",
        "figures/b.png",
    }
    (out / "mine.txt").write_text("the user's own file")
    write_reports(small_result, out, figures=fake_figures(["a.png"]))
    assert not (out / "figures" / "b.png").exists()  # stale: written by the older run only
    assert (out / "figures" / "a.png").exists() and (out / "mine.txt").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".nnrls-out-")]


def _files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}


def _first_run(result: EvaluationResult, tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    """A complete output in ``tmp_path/out`` and its files."""
    out = tmp_path / "out"
    write_reports(result, out, manifest={"run": 1})
    return out, _files(out)


def test_an_interrupted_write_leaves_the_previous_output(
    small_result: EvaluationResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out, before = _first_run(small_result, tmp_path)

    def interrupted(result: object, folder: Path) -> list[str]:
        (folder / "results.csv").write_text("half")
        raise KeyboardInterrupt

    monkeypatch.setattr(rep, "_write_tables", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_reports(small_result, out, manifest={"run": 2})
    assert _files(out) == before
    assert not [p for p in out.iterdir() if p.name.startswith(".nnrls-out-")]


def test_a_failing_report_keeps_the_runs_raw_tables(
    small_result: EvaluationResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pandas as pd

    def broken(*_: object) -> None:
        raise TypeError("a derived table failed")

    # a first run that fails: nothing was there before, and the note says so
    first = tmp_path / "first"
    with monkeypatch.context() as mp:
        mp.setattr(rep, "_intervals", broken)
        with pytest.raises(TypeError, match="a derived table failed") as info:
            write_reports(small_result, first)
    assert "no report was written" in info.value.__notes__[0]
    assert sorted(p.name for p in first.iterdir()) == ["incomplete"]

    out, before = _first_run(small_result, tmp_path)
    (out / "incomplete").mkdir()
    (out / "incomplete" / "old.txt").write_text("an earlier failure's")
    monkeypatch.setattr(rep, "_intervals", broken)
    with pytest.raises(TypeError, match="a derived table failed") as info:
        write_reports(small_result, out, manifest={"run": 2})
    (note,) = info.value.__notes__
    assert "keeps the previous run's complete output" in note and str(out / "incomplete") in note
    assert _files(out) == before  # the previous complete output, manifest included
    kept = sorted(p.name for p in (out / "incomplete").iterdir())
    assert kept == sorted(rep.RAW_TABLES)  # the earlier failure's folder replaced whole
    back = pd.read_csv(out / "incomplete" / "results.csv")
    assert len(back) == len(small_result.file_results()) > 0
    assert not [p for p in out.iterdir() if p.name.startswith(".nnrls-")]

    # a failing figure keeps them too; a file in the way: the report's error, and a note
    shutil.rmtree(out / "incomplete")
    (out / "incomplete").write_text("the user's own file")
    monkeypatch.undo()
    with pytest.raises(TypeError, match="a derived table failed") as info:
        write_reports(small_result, out, figures=broken)  # type: ignore[arg-type]
    assert "could not be kept" in info.value.__notes__[0]
    assert (out / "incomplete").read_text() == "the user's own file"
    (out / "incomplete").unlink()
    with pytest.raises(TypeError, match="a derived table failed"):
        write_reports(small_result, out, figures=broken)  # type: ignore[arg-type]
    assert sorted(p.name for p in (out / "incomplete").iterdir()) == sorted(rep.RAW_TABLES)
    write_reports(small_result, out)  # a complete output supersedes them
    assert not (out / "incomplete").exists() and _files(out).keys() == before.keys()


def test_a_corrupt_cached_model_is_reported_removed_and_retrained(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    rng = np.random.default_rng(0)
    S = np.column_stack([rng.normal(size=(60, 2)), np.ones(60)])
    X = S[:, :1]
    cfg = TrainConfig(hidden=(4,), epochs=2, progress=False)
    fm, cached = train_cached(S, X, cfg, name="m", cache=tmp_path)
    assert not cached
    (path,) = tmp_path.glob("m-*.npz")
    for garbage in (b"", b"not a zip file at all", path.read_bytes()[:100]):
        path.write_bytes(garbage)
        with pytest.warns(RuntimeWarning, match=f"cached model {path}.*removed"):
            again, cached = train_cached(S, X, cfg, name="m", cache=tmp_path)
        assert not cached
        np.testing.assert_array_equal(again.last[0], fm.last[0])  # the same seeded training


def test_a_network_file_with_nan_weights_is_refused(tmp_path: Path) -> None:
    fm = MLPFeatureMap([(np.eye(2), np.zeros(2))], (np.ones((2, 1)), np.zeros(1)))
    fm.hidden[0][0][0, 0] = np.nan
    path = fm.save(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=r"bad\.npz holds non-finite"):
        MLPFeatureMap.load(path)
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.npz is not a readable nnrls network file"):
        MLPFeatureMap.load(tmp_path / "empty.npz")


def test_the_whole_body_rows_reach_results_csv_with_a_joint_column(tmp_path: Path) -> None:
    from ..conftest import require_data_dir

    require_data_dir()
    import pandas as pd

    res = evaluate(["cmu-body", "ti"], ["const-velocity", "kalman-cv", "rls-paa-cv"],
                   ["causal"], quick=True, progress=False, log=None)  # fmt: skip
    write_reports(res, tmp_path)
    df = pd.read_csv(tmp_path / "results.csv")
    assert set(df[df.dataset == "ti"].joint) == {"all"}
    body = df[df.dataset == "cmu-body"]
    assert set(body.method) == {"const-velocity", "kalman-cv", "rls-paa-cv"}
    assert {"all", "arms", "legs", "torso", "head"} <= set(body.joint)
    mp = body[(body.metric == "mpjpe_cm") & (body.joint == "all")]
    assert set(mp.horizon.astype(str)) == {"1", "2", "3", "all"}
    assert (mp.value > 0).all() and np.isfinite(mp.value).all()
    cov = body[body.metric == "coverage95"].value
    assert ((cov >= 0) & (cov <= 1)).all()
    sel = pd.read_csv(tmp_path / "selection.csv")
    assert (sel.dataset == "cmu-body").any() and sel[sel.dataset == "cmu-body"].chosen.any()
    assert (tmp_path / "body.csv").is_file()
    # the one-joint tables do not mix the whole body in
    assert "cmu-body" not in rep.table1(res).index
    # only the figure's method's forecasts travel back from the tasks (they are large)
    assert res.body is not None and res.body.test is not None
    assert set(res.body.forecasts) == {"rls-paa-cv"}
    assert len(res.body.forecasts["rls-paa-cv"]) == len(res.body.test)


def test_a_users_data_set_gets_its_table_row_and_too_few_trials_are_refused() -> None:
    from nnrls.data import generate_ti
    from nnrls.data.trajectory import TrajectorySet
    from nnrls.evaluation.runner import msee_table

    ts = generate_ti(trials_per_class=3, seed=1)
    mine = TrajectorySet(list(ts), "mine")
    res = evaluate([], ["const-velocity"], ["causal"], quick=True, data={"mine": mine},
                   progress=False, log=None)  # fmt: skip
    assert list(msee_table(res.results).index) == ["mine"]
    assert "mine" in rep.table1(res).index
    two = TrajectorySet(list(ts)[:2], "two")
    with pytest.raises(ValueError, match="at least 3"):
        evaluate([], ["const-velocity"], ["causal"], quick=True, data={"two": two},
                 progress=False, log=None)  # fmt: skip


def test_the_estimate_of_a_whole_body_run_does_not_count_one_joint_sets() -> None:
    from ..conftest import require_data_dir

    require_data_dir()
    lines: list[str] = []
    evaluate(["cmu-body"], ["const-velocity"], ["causal"], quick=True, progress=False,
             log=lambda *a: lines.append(" ".join(map(str, a))))  # fmt: skip
    est = [ln for ln in lines if ln.startswith("estimated time:")]
    assert len(est) == 1 and "data set" not in est[0], est  # was "for 0 of 0 data sets"


def test_the_default_whole_body_run_has_simlpe_rows_and_cmu_body_lead_times() -> None:
    """Issue 21: siMLPe and its adaptive last layer are rows of the default run, and
    ``cmu-body`` is in the planning study (1000 ms = 120 frames at 120 Hz)."""
    from ..conftest import require_data_dir

    require_data_dir()
    from nnrls.evaluation.results import PLANNING_MS

    res = evaluate(["cmu-body"], None, ["causal"], quick=True, progress=False, log=None,
                   planning_ms=PLANNING_MS)  # fmt: skip
    body = res.body_results()
    assert {"simlpe", "simlpe-rls", "rls-paa-cv", "zero-velocity"} <= set(body.method)
    assert res.planning is not None
    plan = res.planning.body_results()
    assert set(plan.dataset) == {"cmu-body"} and {"simlpe", "simlpe-rls"} <= set(plan.method)
    assert sorted(plan.lead_ms.dropna().unique()) == [100.0, 250.0, 500.0, 1000.0]


def test_intervals_hold_the_coverage_and_the_planning_study(tmp_path: Path) -> None:
    """intervals.csv: MSEE and coverage intervals of both studies, the point value inside."""
    from nnrls.evaluation.report import _intervals

    require_data_dir()
    mp = pytest.MonkeyPatch()
    mp.setenv("NNRLS_CACHE", str(tmp_path))
    try:
        res = evaluate(["kinect"], ["const-velocity"], ["causal"], quick=True,
                       planning_ms=[100, 250], progress=False, log=None)  # fmt: skip
    finally:
        mp.undo()
    iv = _intervals(res)
    assert set(iv.lead_set) == {"horizon", "planning"}
    assert set(iv.metric) == {"msee_cm2", "coverage95"}
    plan = iv[(iv.lead_set == "planning") & (iv.metric == "coverage95")]
    assert set(plan.horizon) == {"3", "7", "all"}  # 100 and 250 ms at 28.6 Hz
    assert ((plan.lo <= plan.value) & (plan.value <= plan.hi)).all()
