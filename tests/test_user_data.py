"""A user's own data end to end: CSV -> evaluate, train -> model file -> predict."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nnrls.cli import main
from nnrls.data import TrajectorySet, generate_ti, read_csv
from nnrls.predictors import load_predictor


def write_csv(path: Path, trials: int = 4) -> TrajectorySet:
    ts = generate_ti(trials_per_class=trials, seed=3)
    df = ts.to_pandas()
    df["label"] = df["label"].map({1: "reach", 2: "wave", 3: "point", 4: "lift"})
    df = df.drop(columns=["label_name"])
    df.to_csv(path, index=False)
    return ts


def test_evaluate_train_and_predict_on_a_csv(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    csv = tmp_path / "mine.csv"
    write_csv(csv)
    out = tmp_path / "res"
    methods = ["const-velocity", "kalman-cv", "rls-paa-cv"]
    code = main(["evaluate", "--data", str(csv), "--quick", "--no-figures", "--quiet",
                 "--methods", *methods, "--out", str(out)])  # fmt: skip
    assert code == 0
    res = pd.read_csv(out / "results.csv")
    assert set(res.dataset) == {"mine"}
    assert {"const-velocity", "kalman-cv", "rls-paa-cv"} <= set(res.method)
    sel = pd.read_csv(out / "selection.csv")
    assert set(sel.dataset) == {"mine"} and sel.chosen.any()
    model = tmp_path / "model.npz"
    assert main(["train", "--data", str(csv), "--out", str(model), "--quick", "--quiet"]) == 0
    assert "selected: network" in capsys.readouterr().out
    pred = load_predictor(model)
    assert pred.name == "mix-cv"
    forecasts = tmp_path / "f.csv"
    after = tmp_path / "after.npz"
    assert main(["predict", "--model", str(model), "--data", str(csv), "--out",
                 str(forecasts), "--save-model", str(after), "--quiet"]) == 0  # fmt: skip
    f = pd.read_csv(forecasts)
    assert list(f.columns) == ["trial", "frame", "t", "horizon", "lead_ms", "x", "y", "z",
                               "cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz",
                               "cov_zz"]  # fmt: skip
    assert set(f.horizon) == {1, 2, 3} and np.isfinite(f[["x", "cov_xx"]].to_numpy()).all()
    assert (f.cov_xx > 0).all()
    # the forecasts are those of the Python API, frame by frame
    ts = read_csv(csv)
    tr = ts[0]
    p = load_predictor(model)
    p.start(tr.label)
    first = f[(f.trial == tr.trial_id) & (f.horizon == 1)].iloc[0]
    for k in range(int(first.frame) + 1):
        p.observe(tr.positions[k])
    mean, _ = p.forecast()
    np.testing.assert_allclose(mean[:3], first[["x", "y", "z"]].to_numpy(float), rtol=1e-12)
    assert load_predictor(after).name == "mix-cv"


def test_bad_user_inputs_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("trial,frame,x,y\na,0,1,2\n")
    for argv in (
        ["evaluate", "--data", str(bad), "--quick"],
        ["train", "--data", str(bad), "--out", str(tmp_path / "m.npz")],
        ["train", "--data", str(bad)],
        ["predict", "--model", str(tmp_path / "none.npz"), "--data", str(bad), "--out", "x"],
        ["evaluate", "--data-dir", str(tmp_path / "nowhere")],
        ["evaluate", "--methods", "bogus"],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "error:" in err and "Traceback" not in err


def test_a_split_of_trials_that_name_their_group_keeps_each_group_on_one_side() -> None:
    from nnrls.data import Trajectory, TrajectorySet

    trials = [
        Trajectory(np.zeros((5, 3)), 1 + i % 3, f"t{i}", meta={"group": f"take{i % 4}"})
        for i in range(24)
    ]
    for seed in range(5):
        train, test = TrajectorySet(trials, "x").split(0.8, seed=seed, by_group=True)
        g_train = {t.meta["group"] for t in train}
        g_test = {t.meta["group"] for t in test}
        assert g_train and g_test and not g_train & g_test
        assert len(train) + len(test) == 24
    # without by_group (the built-in sets' own splits), trials are split as before
    train, test = TrajectorySet(trials, "x").split(0.8, seed=0)
    assert len(test) == 6 and {t.meta["group"] for t in train} & {t.meta["group"] for t in test}
