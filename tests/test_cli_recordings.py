"""Recordings straight in on the command line, and no half-done output (issue 23).

BVH takes of the Bandai-Namco set and CMU ASF/AMC takes from the data folder are copied
into temporary folders; CSV files are generated.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nnrls.cli import main
from nnrls.data import generate_ti
from nnrls.predictors import load_predictor

from .conftest import require_data_dir

BVH = "bandai-namco-2/data/dataset-2_{}.bvh"
TAKES = ["walk_normal_001", "walk_normal_002", "run_normal_001", "run_normal_002"]


def bvh_folder(tmp_path: Path, takes: list[str] = TAKES) -> Path:
    root = require_data_dir()
    folder = tmp_path / "takes"
    folder.mkdir()
    for t in takes:
        shutil.copy(root / BVH.format(t), folder)
    return folder


def one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("nnrls: error: "), err
    for n in needles:
        assert n in err, err
    return err


def predict_err(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """``nnrls predict ARGV`` (exit 0 asserted); its stderr."""
    capsys.readouterr()
    assert main(["predict", *argv]) == 0
    return capsys.readouterr().err


def csv_file(path: Path, trials: int = 3) -> Path:
    df = generate_ti(trials_per_class=trials, seed=3).to_pandas()
    df.drop(columns=["label_name", "t"]).to_csv(path, index=False)
    return path


def test_a_bvh_folder_with_labels_from_the_file_names_trains_and_predicts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    folder = bvh_folder(tmp_path)
    model = tmp_path / "m.npz"
    assert main(["train", "--data", str(folder), "--joint", "Hand_R", "--labels",
                 r"^dataset-2_([a-z]+)_", "--method", "kalman-cv", "--quick", "--quiet",
                 "--out", str(model)]) == 0  # fmt: skip
    pred = load_predictor(model)
    assert pred.labels == {1: "run", 2: "walk"}
    capsys.readouterr()
    one = folder / f"dataset-2_{TAKES[0]}.bvh"  # one BVH file, its rate from the file
    out = tmp_path / "f.csv"
    assert main(["predict", "--model", str(model), "--data", str(one), "--joint", "Hand_R",
                 "--labels", r"^dataset-2_([a-z]+)_", "--out", str(out)]) == 0  # fmt: skip
    assert "warning" not in capsys.readouterr().err  # 30.00003 fps is the trained 30 fps
    f = pd.read_csv(out)
    assert set(f.trial) == {one.stem} and np.isfinite(f[["x", "cov_xx"]].to_numpy()).all()
    labels = tmp_path / "labels.csv"
    labels.write_text("file,label\n" + "".join(f"dataset-2_{t}.bvh,{t[:4]}\n" for t in TAKES))
    assert main(["predict", "--model", str(model), "--data", str(folder), "--joint", "Hand_R",
                 "--labels", str(labels), "--out", str(out), "--quiet"]) == 0  # fmt: skip
    assert len(set(pd.read_csv(out).trial)) == 4
    capsys.readouterr()
    # without --labels, the model's label the trials run as is said, not left silent;
    # without --joint, the model's joint is forecast (and said)
    assert main(["predict", "--model", str(model), "--data", str(one),
                 "--out", str(out)]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "gives no labels" in err and "1 'run'" in err, err
    assert "forecasting Hand_R, the model's joint" in err, err


def test_a_bvh_file_without_joint_names_the_joints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one = bvh_folder(tmp_path, TAKES[:1]) / f"dataset-2_{TAKES[0]}.bvh"
    assert main(["train", "--data", str(one), "--out", str(tmp_path / "m.npz")]) == 2
    one_line_error(capsys, "--joint NAME", "Hand_R")
    assert not (tmp_path / "m.npz").exists()


def test_one_long_recording_is_fitted_in_segments_refused_below_the_need(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    root = require_data_dir() / "cmu-asf-amc" / "subject02"
    folder = tmp_path / "cmu"
    folder.mkdir()
    for f in ("02.asf", "02_01.amc"):
        shutil.copy(root / f, folder)
    amc = folder / "02_01.amc"
    model = tmp_path / "m.npz"
    base = ["train", "--data", str(amc), "--joint", "rwrist", "--fps", "120",
            "--method", "kalman-cv", "--quick", "--quiet", "--out", str(model)]  # fmt: skip
    assert main(base) == 2
    one_line_error(capsys, "needs at least 2 trials", "holds 1 trial:", "--segment")
    assert main([*base, "--segment", "0.04"]) == 2  # 5 frames at 120 fps < N + M = 6
    one_line_error(capsys, "needs at least 6 frames", "--segment 0.05")
    assert not model.exists()
    assert main([*base, "--segment", "0.05"]) == 0  # exactly what it needs
    assert main([*base, "--segment", "1"]) == 0
    header = json.loads(__import__("zipfile").ZipFile(model).read("header.json"))
    assert header["meta"]["segment_seconds"] == 1.0 and header["meta"]["trials"] >= 2
    sha = hashlib.sha256(amc.read_bytes()).hexdigest()
    assert header["meta"]["files_sha256"] == {str(amc): sha}


@pytest.mark.parametrize("case", ["one-trial", "one-trial-per-label"])
def test_evaluate_on_too_little_data_is_one_line_and_leaves_no_folder(
    tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str]
) -> None:
    if case == "one-trial":
        folder = bvh_folder(tmp_path, TAKES[:1])
        argv = ["--data", str(folder), "--joint", "Hand_R"]
        needles = ["evaluate needs at least 3 trials", "--segment"]
    else:
        takes = ["walk_normal_001", "run_normal_001", "wave-both-hands_normal_001"]
        folder = bvh_folder(tmp_path, takes)
        argv = ["--data", str(folder), "--joint", "Hand_R", "--labels", r"^dataset-2_([a-z-]+)_"]
        needles = ["no label", "has two trials"]
    out = tmp_path / "res"
    assert main(["evaluate", *argv, "--quick", "--out", str(out)]) == 2
    one_line_error(capsys, *needles)
    assert not out.exists()


def test_an_interrupted_or_failed_evaluate_leaves_no_empty_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import nnrls.evaluation

    csv = csv_file(tmp_path / "d.csv")
    for exc in (KeyboardInterrupt(), MemoryError()):

        def stop(*a: object, _exc: BaseException = exc, **k: object) -> None:
            raise _exc

        monkeypatch.setattr(nnrls.evaluation, "evaluate", stop)
        out = tmp_path / "res"
        argv = ["evaluate", "--data", str(csv), "--fps", "20", "--quick", "--out", str(out)]
        if isinstance(exc, KeyboardInterrupt):
            assert main(argv) == 130
        else:
            with pytest.raises(MemoryError):
                main(argv)
        assert not out.exists()


def test_a_data_run_records_its_files_and_writes_only_the_tables_that_apply(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    csv = csv_file(tmp_path / "d.csv")
    out = tmp_path / "res"
    assert main(["evaluate", "--data", str(csv), "--fps", "20", "--quick", "--no-figures",
                 "--quiet", "--methods", "const-velocity", "kalman-cv",
                 "--out", str(out)]) == 0  # fmt: skip
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["data_files_sha256"] == {
        str(csv): hashlib.sha256(csv.read_bytes()).hexdigest()
    }
    assert not (out / "body.csv").exists() and "body.csv" not in manifest["files"]
    table = (out / "table1.md").read_text()
    assert "cmu-paper" not in table and ": paper" not in table  # no empty paper columns
    assert "Table I columns" not in (out / "table1.tex").read_text()


def test_predict_at_another_rate_warns_in_plain_numbers_with_a_remedy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    csv = csv_file(tmp_path / "d.csv")
    model = tmp_path / "m.npz"
    assert main(["train", "--data", str(csv), "--fps", "20", "--method", "kalman-cv",
                 "--quick", "--quiet", "--out", str(model)]) == 0  # fmt: skip
    capsys.readouterr()
    argv = ["predict", "--model", str(model), "--data", str(csv), "--fps", "30.0000003"]
    assert main([*argv, "--out", str(tmp_path / "f.csv"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "at 30 fps, the model was trained at 20 fps" in err and "resample" in err, err
    assert "[" not in err, err  # not a raw list of floats


def test_model_files_that_are_damaged_old_or_foreign_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from nnrls.predictors import KalmanPredictor
    from tests.predictors.test_model_files import old_pickle_file

    csv = csv_file(tmp_path / "d.csv")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    old = old_pickle_file(KalmanPredictor("cv", q=1e-4, r=1e-4), tmp_path / "old.npz")
    npz = tmp_path / "arrays.npz"
    np.savez(npz, a=np.zeros(3))
    for model, needle in ((bad, "not an nnrls model file"), (old, "allow_pickle=True"),
                          (npz, "no header.json"), (tmp_path, "is a folder")):  # fmt: skip
        out = tmp_path / "f.csv"
        argv = ["predict", "--model", str(model), "--data", str(csv), "--fps", "20"]
        assert main([*argv, "--out", str(out)]) == 2
        one_line_error(capsys, needle)
        assert not out.exists()


def test_outputs_under_a_file_fail_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = csv_file(tmp_path / "d.csv")
    blocker = tmp_path / "file"
    blocker.write_text("")
    argv = ["train", "--data", str(csv), "--fps", "20", "--out", str(blocker / "m.npz")]
    assert main(argv) == 2
    one_line_error(capsys, "lies under a file", "give a path in a folder")


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda df: df.assign(trial=df.trial.where(df.index != 3, "")), "'trial', line 5"),
        (
            lambda df: df.assign(label=df.label.astype(object).where(df.index != 2, None)),
            "every row needs a label",
        ),
        (lambda df: df.assign(x=df.x.where(df.index != 4, 1e200)), "'x', line 6"),
        (lambda df: df.assign(x=df.x > 0), "'x' must hold real numbers"),
        (lambda df: df.assign(frame=df.frame.where(df.index != 1, 0)), "frame 0 repeats"),
    ],
    ids=["empty-trial", "empty-label", "huge-x", "boolean-x", "duplicate-frame"],
)
def test_a_bad_csv_cell_is_named_by_file_line_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: object, needle: str
) -> None:
    df = pd.read_csv(csv_file(tmp_path / "d.csv"))
    df = edit(df)  # type: ignore[operator]
    df.to_csv(tmp_path / "e.csv", index=False)
    argv = ["train", "--data", str(tmp_path / "e.csv"), "--fps", "20"]
    assert main([*argv, "--out", str(tmp_path / "m.npz")]) == 2
    one_line_error(capsys, "e.csv", needle)


def test_predict_names_forecasts_by_the_files_own_frame_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A CSV whose frames count from 100, with its first frame impossible (trimmed): the
    forecasts' `frame` column gives the file's numbers, not a count from the first frame
    kept (which would shift every forecast by 101 frames without a word)."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    train = csv_file(tmp_path / "train.csv")
    df = pd.read_csv(train)
    df["frame"] += 100
    first = df.groupby("trial").head(1).index
    df.loc[first, ["x", "y", "z"]] = 0.0  # a joint at the origin: trimmed on reading
    shifted = tmp_path / "shifted.csv"
    df.to_csv(shifted, index=False)
    model = tmp_path / "m.npz"
    assert main(["train", "--data", str(train), "--fps", "30", "--method", "kalman-cv",
                 "--quick", "--quiet", "--out", str(model)]) == 0  # fmt: skip
    out = tmp_path / "f.csv"
    err = predict_err(capsys, "--model", str(model), "--data", str(shifted), "--quiet",
                      "--out", str(out))  # fmt: skip
    assert "the first frame trimmed" in err
    f = pd.read_csv(out)
    for trial, g in df.groupby("trial"):
        made = f[f.trial == str(trial)].frame
        assert made.max() == g.frame.max()  # the last forecast is made at the last frame
        assert made.min() > g.frame.min() + 1  # after the trimmed frame 100 and the history
        assert set(made) <= set(g.frame)
    from nnrls.data import read_csv

    with pytest.warns(Warning, match="trimmed"):
        ts = read_csv(shifted, fps=30.0)
    assert [t.first_frame for t in ts] == [101] * len(ts)
    back = ts.to_pandas()
    assert back.groupby("trial").frame.min().eq(101).all()


def test_new_user_trial_findings_on_ids_labels_units_and_outputs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The new-user trial on 6cb872f: trial ids that look like numbers were changed ("001"
    read as 1, "1" and "01" merged); integer labels given to a named model ran by number
    without a word; --save-model onto --out replaced the forecasts; centimetre data whose
    far frames were trimmed was fitted on the few frames left; train did not say the
    label table it numbered."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    df = pd.read_csv(csv_file(tmp_path / "a.csv"))
    df["label"] = df["label"].map({1: "walk", 2: "run"})
    df["trial"] = df["trial"].map({t: f"{i:03d}" for i, t in enumerate(sorted(set(df.trial)))})
    named = tmp_path / "named.csv"
    df.to_csv(named, index=False)
    model = tmp_path / "m.npz"
    capsys.readouterr()
    assert main(["train", "--data", str(named), "--fps", "30", "--method", "kalman-cv",
                 "--quick", "--quiet", "--out", str(model)]) == 0  # fmt: skip
    assert "labels: 1 'run', 2 'walk'" in capsys.readouterr().out
    out = tmp_path / "f.csv"
    assert main(["predict", "--model", str(model), "--data", str(named), "--quiet",
                 "--out", str(out)]) == 0  # fmt: skip
    assert set(pd.read_csv(out, dtype={"trial": str}).trial) == set(df.trial)  # "000", ...
    two = df[df.trial.isin(["000", "001"])].copy()
    two.loc[two.trial == "001", "trial"] = "00"  # "000" and "00": two trials, not one
    two.to_csv(tmp_path / "two.csv", index=False)
    assert main(["predict", "--model", str(model), "--data", str(tmp_path / "two.csv"),
                 "--quiet", "--out", str(out)]) == 0  # fmt: skip
    assert sorted(set(pd.read_csv(out, dtype={"trial": str}).trial)) == ["00", "000"]
    numbered = tmp_path / "numbered.csv"
    df.assign(label=df.label.map({"walk": 1, "run": 2})).to_csv(numbered, index=False)
    capsys.readouterr()
    assert main(["predict", "--model", str(model), "--data", str(numbered),
                 "--out", str(out)]) == 0  # fmt: skip
    assert "labels its trials by number (1, 2), the model by name" in capsys.readouterr().err
    assert main(["predict", "--model", str(model), "--data", str(named), "--out", str(out),
                 "--save-model", str(out)]) == 2  # fmt: skip
    one_line_error(capsys, "--save-model", "is the --out file")
    cm = tmp_path / "cm.csv"
    df.assign(x=df.x * 100, y=df.y * 100, z=df.z * 100).to_csv(cm, index=False)
    if pd.read_csv(cm)[["x", "y", "z"]].abs().to_numpy().max() > 50:
        assert main(["train", "--data", str(cm), "--fps", "30", "--method", "kalman-cv",
                     "--quick", "--quiet", "--out", str(tmp_path / "cm.npz")]) == 2  # fmt: skip
        one_line_error(capsys, "--unit 0.01")
        assert not (tmp_path / "cm.npz").exists()


def test_resampled_trials_give_each_forecasts_time_on_the_files_clock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """With --resample the `frame` column numbered the resampled frames (5 frames off after
    a 0.2 s gap), without a word: now a warning says so and `t` gives each forecast's time
    on the file's clock."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    train = csv_file(tmp_path / "train.csv")
    model = tmp_path / "m.npz"
    assert main(["train", "--data", str(train), "--fps", "30", "--method", "const-velocity",
                 "--quick", "--quiet", "--out", str(model)]) == 0  # fmt: skip
    df = pd.read_csv(train)
    one = df[df.trial == df.trial.iloc[0]].copy()
    one["t"] = 5.0 + one.frame / 30.0 + np.where(one.frame >= 20, 0.2, 0.0)
    gap = tmp_path / "gap.csv"
    one.to_csv(gap, index=False)
    out = tmp_path / "f.csv"
    err = predict_err(capsys, "--model", str(model), "--data", str(gap), "--resample",
                      "--out", str(out))  # fmt: skip
    assert "resampled to one rate" in err
    f = pd.read_csv(out)
    early = f[f.frame < 15].drop_duplicates("frame")
    np.testing.assert_allclose(early.t, 5.0 + early.frame / 30.0, atol=1e-9)
    assert f.t.max() == pytest.approx(one.t.max(), abs=1 / 30)


def test_a_file_with_numbers_and_names_is_matched_by_name_and_its_times_from_row_0(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The re-check on 6dbb577: a CSV as to_pandas() writes it (numbers and label_name) was
    warned of as "labelled by number", and ran by number where its numbers contradict
    the model's names; a trial whose first t cell is empty had every t one frame late."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    df = pd.read_csv(csv_file(tmp_path / "a.csv"))
    df["label_name"] = df["label"].map({1: "walk", 2: "run"})
    both = tmp_path / "both.csv"
    df.to_csv(both, index=False)
    model = tmp_path / "m.npz"
    assert main(["train", "--data", str(both), "--fps", "30", "--method", "kalman-cv",
                 "--quick", "--quiet", "--out", str(model)]) == 0  # fmt: skip
    assert load_predictor(model).labels == {1: "walk", 2: "run"}
    out, swapped_out = tmp_path / "f.csv", tmp_path / "g.csv"
    err = predict_err(capsys, "--model", str(model), "--data", str(both), "--out", str(out))
    assert "by number" not in err, err
    swapped = tmp_path / "swapped.csv"  # the numbers of another numbering, the names right
    df.assign(label=df.label.map({1: 2, 2: 1})).to_csv(swapped, index=False)
    predict_err(capsys, "--model", str(model), "--data", str(swapped), "--out", str(swapped_out))
    pd.testing.assert_frame_equal(pd.read_csv(out), pd.read_csv(swapped_out))
    from nnrls.data import read_csv

    table = load_predictor(model).labels
    right = {t.trial_id: t.label for t in read_csv(both, fps=30.0, label_names=table)}
    assert {t.trial_id: t.label for t in read_csv(swapped, fps=30.0, label_names=table)} == right
    assert set(right.values()) == {1, 2}  # by name: the file's numbers are not used
    # a name missing on one row, names that contradict a text label, an empty label cell:
    # refused (one empty label_name cell dropped the names, and the numbers ran)
    edits: list[tuple[pd.DataFrame, str]] = [
        (df.assign(label_name=df.label_name.where(df.index != 5)),
         "column 'label_name', line 7: empty cell"),
        (df.assign(label=df.label_name.map({"walk": "run", "run": "walk"})),
         "label 'run' and label_name 'walk' disagree"),
        (df.assign(label=df.label.where(df.index != 3)), "column 'label' holds an empty cell"),
    ]  # fmt: skip
    for edited, text in edits:
        bad = tmp_path / "bad.csv"
        edited.to_csv(bad, index=False)
        with pytest.raises(ValueError, match=text):
            read_csv(bad, fps=30.0, label_names=table)
    timed = df.assign(t=2.0 + df.frame / 30.0)
    timed.loc[timed.groupby("trial").head(1).index, "t"] = np.nan  # no time at row 0
    gap = tmp_path / "t.csv"
    timed.to_csv(gap, index=False)
    predict_err(capsys, "--model", str(model), "--data", str(gap), "--out", str(out))
    f = pd.read_csv(out)
    np.testing.assert_allclose(f.t, 2.0 + f.frame / 30.0, atol=1e-9)
