"""The cross-validated selection: grouped folds, calibration, and no test trial read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from nnrls.data import Trajectory, TrajectorySet
from nnrls.evaluation import evaluate
from nnrls.evaluation import runner as runner_module
from nnrls.evaluation.selection import (
    AGGREGATIONS,
    GRID,
    Adaptation,
    Selection,
    calibration_scales,
    fold_indices,
)
from nnrls.predictors import TrialResult


def test_folds_hold_out_whole_trials_each_once() -> None:
    ts = TrajectorySet(
        [Trajectory(np.zeros((10 + i, 3)), 1 + i % 2, f"t{i}") for i in range(10)], "x"
    )
    folds = fold_indices(ts, 3)
    assert len(folds) == 3
    held = sorted(i for _, h in folds for i in h)
    assert held == list(range(10))
    for fit, h in folds:
        assert not set(fit) & set(h) and sorted(fit + h) == list(range(10))


def test_calibration_scales_give_95_percent_on_the_calibration_rows() -> None:
    g = np.random.default_rng(0)
    K = 4000
    covs = np.tile(np.eye(9) * 1e-4, (K, 1, 1))
    errs = g.normal(size=(K, 9)) * 0.02  # twice the stated spread
    res = TrialResult(np.arange(K), np.zeros((K, 9)), covs, errs, np.zeros(K), 1, "causal")
    s = calibration_scales([res], 3)
    np.testing.assert_allclose(s, 4.0, rtol=0.1)
    # scaled, each horizon covers 95 % of these rows
    for h in range(3):
        d2 = np.sum(errs[:, 3 * h : 3 * h + 3] ** 2, axis=1) / (1e-4 * s[h])
        assert np.mean(d2 <= chi2.ppf(0.95, 3)) == pytest.approx(0.95, abs=2e-3)


def test_a_selection_round_trips_through_json() -> None:
    sel = Selection("ti", "rel-residual", GRID[3], (1.0, 2.0, 3.0), 0.9, (1.1, 1.2, 1.3), ())
    assert Selection.from_json(sel.to_json()) == sel
    other = Selection("ti", "paper", GRID[1], (1.0,), 0.0, (), (), aggregation=AGGREGATIONS[3])
    assert Selection.from_json(other.to_json()).aggregation == ("ml-poly", "label")
    assert Adaptation(0.0, 1.0, "trial").label == "static"


def test_the_selection_never_reads_a_test_trial(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Perturbing (and reordering) the test trials changes no selected setting."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    methods = ["rls-paa-cv", "mix-cv"]
    a = evaluate(["ti"], methods, quick=True, progress=False)
    real_load = runner_module.load_dataset  # type: ignore[attr-defined]

    def perturbed(name: str, **kw: object) -> tuple[TrajectorySet, TrajectorySet]:
        train, test = real_load(name, **kw)  # type: ignore[arg-type]
        g = np.random.default_rng(1)
        noisy = [
            Trajectory(tr.positions + g.normal(size=tr.positions.shape), tr.label, tr.trial_id)
            for tr in reversed(list(test))
        ]
        return train, TrajectorySet(noisy, test.name)

    monkeypatch.setattr(runner_module, "load_dataset", perturbed)
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache2"))  # no cached selection
    b = evaluate(["ti"], methods, quick=True, progress=False)
    pd.testing.assert_frame_equal(a.selection_table(), b.selection_table())
    assert a.selections == b.selections
    # the scores on the test trials did move
    ka = a.results[a.results.metric == "msee_cm2"].value.to_numpy()
    kb = b.results[b.results.metric == "msee_cm2"].value.to_numpy()
    assert not np.allclose(ka, kb)
    table = a.selection_table()
    assert {"dataset", "candidate", "fold", "metric", "value", "chosen"} <= set(table.columns)
    assert table.chosen.any()
    # the aggregation of mix-cv: its four settings scored on every fold, the one with
    # the lowest mean held-out MSEE chosen (and used)
    agg = table[table.candidate.str.startswith("mix-cv ")]
    assert set(agg.candidate) == {f"mix-cv {m} {r}" for m, r in AGGREGATIONS}
    means = agg.groupby("candidate").value.mean()
    assert set(agg[agg.chosen].candidate) == {means.idxmin()}
    chosen = a.selections[(0, "ti")].aggregation
    assert f"mix-cv {chosen[0]} {chosen[1]}" == means.idxmin()


def test_the_warm_up_takes_every_label_in_turn() -> None:
    """A set ordered by label (four jumps, then two walks) warms up on both labels."""
    from nnrls.evaluation.agg_selection import spread_trials

    pos = np.zeros((10, 3))
    trials = TrajectorySet(
        [Trajectory(pos, label=1 if i < 4 else 2, trial_id=f"t{i}") for i in range(6)], "x"
    )
    picked = spread_trials(trials, 30)
    assert [t.trial_id for t in picked] == ["t0", "t4", "t1"]
    assert [t.trial_id for t in spread_trials(trials, 10_000)] == [
        "t0", "t4", "t1", "t5", "t2", "t3"
    ]  # fmt: skip


def test_a_fits_selection_in_parallel_steps_equals_one_select(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``nnrls train``'s selection (its steps as tasks on two workers) scores and chooses
    as :func:`select` does in one go, and makes the MEKF, SGD and Adam rows only for a
    method that uses them (then adds them to the cached selection)."""
    from nnrls.data import generate_ti, prepare
    from nnrls.data.glitches import mark_glitches
    from nnrls.evaluation.fit import fit_method
    from nnrls.evaluation.methods import SHARED_FITS
    from nnrls.evaluation.selection import (
        CANDIDATES,
        PARTNERS,
        cached_selection,
        select,
        train_candidate,
    )

    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    data = generate_ti(trials_per_class=3, seed=2)
    got = fit_method(data, "rls-paa-cv", quick=True, jobs=2, progress=False).selection  # type: ignore[attr-defined]
    train = prepare(mark_glitches(data))
    folds = fold_indices(train, 2)
    nets = {(c, f): train_candidate(train.name, c, TrajectorySet([train[i] for i in fit],
                                    train.name), 0, 5, f"fold{f}", 3, 3)
            for c in CANDIDATES for f, (fit, _) in enumerate(folds)}  # fmt: skip
    kalman = {p: SHARED_FITS[p](train, True, 3, 3) for p in PARTNERS}
    want = select(train.name, train, nets, kalman, n_folds=2, quick=True)
    assert (got.candidate, got.adaptation, got.aggregation) == (
        want.candidate, want.adaptation, want.aggregation)  # fmt: skip
    assert got.online == {}  # rls-paa-cv does not use them: not made
    np.testing.assert_allclose(got.scales, want.scales, rtol=1e-12)
    assert [{k: v for k, v in r.items() if k != "value"} for r in got.rows] == [
        {k: v for k, v in r.items() if k != "value"} for r in want.rows]  # fmt: skip
    np.testing.assert_allclose([r["value"] for r in got.rows],
                               [r["value"] for r in want.rows], rtol=1e-12)  # fmt: skip
    # an evaluation (which runs the MEKF rows) does not take it; a fit of mekf completes it
    assert cached_selection(train.name, train, 2, True, 0, (3, 3))[1] is None
    mekf = fit_method(data, "mekf", quick=True, jobs=1, progress=False).selection  # type: ignore[attr-defined]
    assert set(mekf.online) == {"mekf-last", "mekf", "sgd", "adam"}
    assert mekf.rows[: len(got.rows)] == got.rows and len(mekf.rows) > len(got.rows)
    assert cached_selection(train.name, train, 2, True, 0, (3, 3))[1] == mekf
