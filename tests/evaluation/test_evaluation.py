"""Evaluation: metrics against direct formulas, the driver, the reports and the CLI."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2, multivariate_normal

from nnrls.cli import main
from nnrls.evaluation import evaluate, format_table1, table1, write_reports
from nnrls.evaluation.metrics import score_trials
from nnrls.predictors import TrialResult


def fake_results(seed: int) -> list[TrialResult]:
    g = np.random.default_rng(seed)
    out = []
    for _ in range(3):
        K = 50
        A = g.normal(size=(K, 9, 9)) * 0.01
        covs = A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(9)
        means = g.normal(size=(K, 9))
        errs = np.array([g.multivariate_normal(np.zeros(9), c) for c in covs])
        out.append(
            TrialResult(np.arange(K), means, covs, means + errs, np.full(K, 1e-4), 1, "causal")
        )
    return out


def test_metrics_match_direct_formulas() -> None:
    res = fake_results(0)
    rows = pd.DataFrame(score_trials(res, 3))

    def get(metric: str, h: int | str = "all", axis: str = "all") -> float:
        sel = rows[(rows.metric == metric) & (rows.horizon == h) & (rows.axis == axis)]
        return float(sel.value.iloc[0])

    E = np.concatenate([r.errors for r in res]) * 100
    C = np.concatenate([r.covs for r in res])
    assert get("msee_cm2") == pytest.approx(np.mean(E**2))
    assert get("rmse_cm") == pytest.approx(np.sqrt(np.mean(E**2)))
    assert get("msee_cm2", 2) == pytest.approx(np.mean(E[:, 3:6] ** 2))
    assert get("msee_cm2", "all", "y") == pytest.approx(np.mean(E[:, 1::3] ** 2))
    e2, c2 = E[:, 3:6] / 100, C[:, 3:6, 3:6]
    inside = [x @ np.linalg.solve(c, x) <= chi2.ppf(0.95, 3) for x, c in zip(e2, c2, strict=True)]
    assert get("coverage95", 2) == pytest.approx(np.mean(inside))
    nll = [-multivariate_normal(np.zeros(3), c).logpdf(x) for x, c in zip(e2, c2, strict=True)]
    assert get("nll", 2) == pytest.approx(np.mean(nll))
    vol = [4 / 3 * np.pi * np.sqrt(np.linalg.det(chi2.ppf(0.95, 3) * c)) * 1e6 for c in c2]
    assert get("volume_cm3", 2) == pytest.approx(np.mean(vol))
    assert get("step_us") == pytest.approx(100.0)
    assert 0.85 < get("coverage95") < 1.0  # the errors were drawn from the covariances


def test_evaluate_quick_on_the_artificial_sets(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    methods = ["rls-paa", "nn-static", "kalman-cv", "const-velocity"]
    a = evaluate(["tv"], methods, quick=True, progress=False, jobs=1)
    b = evaluate(["tv"], methods, quick=True, progress=False, jobs=2)
    assert set(a.results.columns) == {
        "seed",
        "dataset",
        "method",
        "protocol",
        "horizon",
        "axis",
        "metric",
        "value",
        "lead_ms",
        "lead_set",
        "lead_asked_ms",
    }
    # the lead time of each horizon in milliseconds, at tv's 20 Hz
    h1 = a.results[a.results.horizon == "1"]
    assert set(h1.lead_ms) == {50.0} and set(a.results.lead_set) == {"horizon"}
    assert set(a.results.metric) == {
        "msee_cm2",
        "rmse_cm",
        "coverage95",
        "nll",
        "volume_cm3",
        "step_us",
    }
    assert set(a.results.protocol) == {"causal", "apriori", "aposteriori"}
    # the paper's protocols only for the adaptive networks
    assert set(a.results[a.results.protocol != "causal"].method) == {"rls-paa"}
    keep = a.results.metric != "step_us"
    pd.testing.assert_frame_equal(
        a.results[keep].reset_index(drop=True),
        b.results[b.results.metric != "step_us"].reset_index(drop=True),
    )
    t1 = table1(a)
    assert t1.loc["tv", "RLS-PAA: paper"] == 2.23
    assert "Quick run" in format_table1(a)
    paths = write_reports(a, tmp_path / "out")
    assert {p.name for p in paths} >= {"results.csv", "table1.md", "table1.csv", "table1.tex"}
    back = pd.read_csv(tmp_path / "out" / "results.csv")
    assert len(back) == len(a.results)


def test_a_dask_local_cluster_gives_the_results_of_one_job(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("dask.distributed")
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    methods = ["rls-paa", "kalman-cv", "particle-cv"]
    kw: dict[str, Any] = {"quick": True, "progress": False, "seeds": [0, 1]}
    a = evaluate(["ti"], methods, jobs=1, **kw)
    # a LocalCluster of two single-threaded worker processes, started and closed here
    b = evaluate(["ti"], methods, jobs=2, scheduler="local", **kw)
    assert set(a.results.seed) == {0, 1}
    keep_a, keep_b = a.results.metric != "step_us", b.results.metric != "step_us"
    pd.testing.assert_frame_equal(
        a.results[keep_a].reset_index(drop=True), b.results[keep_b].reset_index(drop=True)
    )


def test_evaluate_skips_missing_data_with_a_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NNRLS_DATA", str(tmp_path / "nothing"))
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    lines: list[str] = []
    res = evaluate(
        ["kinect", "ti"],
        ["const-velocity"],
        ["causal"],
        quick=True,
        progress=False,
        log=lines.append,
    )
    assert "kinect" in res.skipped and "nnrls data download" in res.skipped["kinect"]
    assert any(line.startswith("skipped kinect") for line in lines)
    assert set(res.results.dataset) == {"ti"}
    # a whole-body set without its data is skipped too (the time estimate reads it first)
    res = evaluate(["ti", "bandai-body"], ["const-velocity"], ["causal"], quick=True,
                   progress=False, log=lines.append)  # fmt: skip
    assert "bandai-body" in res.skipped and set(res.results.dataset) == {"ti"}
    # and one that no asked method runs on is passed over with a word, not a KeyError
    lines.clear()
    evaluate(["ti", "cmu-body"], ["rls-linear"], ["causal"], quick=True, progress=False,
             log=lines.append)  # fmt: skip
    assert any(line.startswith("skipped cmu-body: none of the whole-body") for line in lines)


def test_cli_evaluate_quick_writes_everything(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import matplotlib
    import matplotlib.pyplot as plt

    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "res"
    backend, figures = matplotlib.get_backend(), plt.get_fignums()
    code = main(
        [
            "evaluate",
            "--quick",
            "--datasets",
            "ti",
            "--methods",
            "rls-paa",
            "identifier",
            "nn-static",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "not the paper's numbers" in text and "rls-paa (paper)" in text
    assert max(len(line) for line in text.splitlines()) <= 100  # fits a terminal
    assert "RLS-PAA: paper" in (out / "table1.md").read_text()
    assert (out / "table1.md").is_file() and (out / "results.csv").is_file()
    assert (out / "figures" / "errors_ti.png").is_file()
    assert (out / "figures" / "calibration.pdf").is_file()
    # the user's backend and pyplot state are left as they were
    assert matplotlib.get_backend() == backend and plt.get_fignums() == figures


def test_figures_saved_by_processes_equal_those_saved_in_turn(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hashlib

    import matplotlib

    from nnrls.plotting import plot_body, save_figures

    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    res = evaluate(["ti"], ["rls-paa", "identifier", "kalman-cv"], ["causal"], quick=True,
                   progress=False, log=None)  # fmt: skip
    with matplotlib.rc_context({"savefig.facecolor": "0.9"}):  # reaches the processes
        one = save_figures(res, tmp_path / "one")
        two = save_figures(res, tmp_path / "two", jobs=2)
    assert [p.name for p in one] == [p.name for p in two] and len(one) >= 6
    for a, b in zip(one, two, strict=True):
        assert a.is_file() and b.is_file()
        if a.suffix == ".png":  # a PDF holds its time of creation
            assert (
                hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
            ), a.name
    with pytest.raises(ValueError, match="jobs"):
        save_figures(res, tmp_path / "bad", jobs=0)
    with pytest.raises(ValueError, match="method must be one of"):
        plot_body(res, tmp_path / "bad", method="kalman-cv")  # its forecasts are not kept


def test_reproduce_kinect(data_dir: Path) -> None:
    from nnrls.evaluation.reproduce import reproduce

    r = reproduce("kinect")
    assert r.max_diff_first_5100 < 1e-10
    assert r.authors_msee_cm2 == pytest.approx(r.ours_aposteriori_msee_cm2, rel=1e-6)
    assert r.static_test_msee_cm2 == pytest.approx(5.435, abs=5e-4)
    assert r.max_gain_antiwindup <= 1e4 * (1 + 1e-9) < r.max_gain
