"""Labels are matched by name through the model's label table, everywhere (issue 23)."""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nnrls.cli import main
from nnrls.data import read_csv
from nnrls.predictors import SemiAdaptivePredictor, load_predictor
from nnrls.predictors.labels import UnseenLabelWarning
from tests.predictors.test_predictors import NET, TRAIN, wiggle

NAMES = {1: "lift", 2: "point", 3: "reach"}


def model(tmp_path: Path) -> Path:
    """A three-label network predictor (the label moves its forecasts), saved."""
    pred = SemiAdaptivePredictor(NET, F0=10.0).fit(TRAIN).set_labels(NAMES, fallback=2)
    return Path(pred.save(tmp_path / "model.npz", meta={"fps": [20.0]}))


def write(path: Path, names: list[str]) -> dict[str, str]:
    """Trials named t<i> with the given label names (in that order); trial -> name."""
    rows = []
    for i, name in enumerate(names):
        P = wiggle(30 + i, T=14)
        rows += [(f"t{i}", k, *P[k], name) for k in range(len(P))]
    pd.DataFrame(rows, columns=["trial", "frame", "x", "y", "z", "label"]).to_csv(
        path, index=False
    )
    return {f"t{i}": n for i, n in enumerate(names)}


def reference(path: Path, trial: str, label: int) -> np.ndarray:
    """Horizon-1 means of one trial run with the right integer label by the API."""
    i = int(trial[1:])
    res = load_predictor(path).run_trial(wiggle(30 + i, T=14), label)
    return res.means[:, :3]


SUBSETS = [list(c) for r in (1, 2, 3) for c in itertools.combinations(NAMES.values(), r)]


def test_the_label_moves_the_forecast(tmp_path: Path) -> None:
    m = model(tmp_path)
    assert not np.allclose(reference(m, "t0", 1), reference(m, "t0", 3))


@pytest.mark.parametrize("subset", SUBSETS, ids=["+".join(s) for s in SUBSETS])
def test_every_label_subset_runs_with_the_models_numbers(
    tmp_path: Path, subset: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    m = model(tmp_path)
    names = list(reversed(subset)) * 2  # any order, each name twice
    trials = write(tmp_path / "d.csv", names)
    by_name = {v: k for k, v in NAMES.items()}
    # the command line
    assert main(["predict", "--model", str(m), "--data", str(tmp_path / "d.csv"),
                 "--out", str(tmp_path / "f.csv"), "--quiet"]) == 0  # fmt: skip
    assert "warning" not in capsys.readouterr().err
    f = pd.read_csv(tmp_path / "f.csv")
    # read_csv given the model's table
    ts = read_csv(tmp_path / "d.csv", fps=20.0, label_names=load_predictor(m).labels)
    for tr in ts:
        want = reference(m, tr.trial_id, by_name[trials[tr.trial_id]])
        assert tr.label == by_name[trials[tr.trial_id]]
        got = f[(f.trial == tr.trial_id) & (f.horizon == 1)][["x", "y", "z"]].to_numpy()
        np.testing.assert_allclose(got[: len(want)], want, rtol=1e-12)
        # load_predictor(...).run_trial with the name
        by_api = load_predictor(m).run_trial(tr.positions, trials[tr.trial_id])
        np.testing.assert_array_equal(by_api.means[:, :3], want)


def test_an_unseen_label_warns_once_and_runs_as_the_fallback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m = model(tmp_path)
    trials = write(tmp_path / "d.csv", ["push", "push", "lift", "wave"])
    assert main(["predict", "--model", str(m), "--data", str(tmp_path / "d.csv"),
                 "--out", str(tmp_path / "f.csv"), "--quiet"]) == 0  # fmt: skip
    err = capsys.readouterr().err.splitlines()
    assert len([e for e in err if "'push'" in e]) == 1 and len(err) == 2
    assert "fallback label 2 'point'" in err[0]
    f = pd.read_csv(tmp_path / "f.csv")
    for trial, name in trials.items():
        label = {"lift": 1}.get(name, 2)
        want = reference(m, trial, label)
        got = f[(f.trial == trial) & (f.horizon == 1)][["x", "y", "z"]].to_numpy()
        np.testing.assert_allclose(got[: len(want)], want, rtol=1e-12)
    pred = load_predictor(m)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        pred.run_trial(wiggle(1), "push")
        pred.run_trial(wiggle(1), 7)
        pred.run_trial(wiggle(1), "push")
    assert [type(x.message) for x in w] == [UnseenLabelWarning] * 2


def test_a_label_table_is_validated() -> None:
    pred = SemiAdaptivePredictor(NET, F0=10.0)
    for bad, exc in (({}, TypeError), ({"a": "x"}, TypeError), ({1: 2}, TypeError),
                     ({1: "a", 2: "a"}, ValueError)):  # fmt: skip
        with pytest.raises(exc, match="labels"):
            pred.set_labels(bad)
    with pytest.raises(ValueError, match="fallback"):
        pred.set_labels({1: "a"}, fallback=3)
    assert pred.labels is None


def test_a_number_given_as_text_runs_as_that_number_where_the_table_has_no_names() -> None:
    """The Stone Soup plugin's ``label="1"`` (text from a config file) ran as the fallback
    label 2 of an unnamed table, with a warning that "'1' is not in the table (1, 2)"."""
    from nnrls.predictors import KalmanPredictor

    unnamed = KalmanPredictor("cv", q=1e-4, r=1e-4).set_labels({1: "", 2: ""}, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        unnamed.start(" 1")
    assert unnamed._label == 1
    named = KalmanPredictor("cv", q=1e-4, r=1e-4).set_labels({1: "a", 2: "b"}, 2)
    with pytest.warns(UnseenLabelWarning, match="the number 1, not the text"):
        named.start("1")  # a name table: "1" is no name of it, and is said to be text
    assert named._label == 2
