"""Readers and the command line refuse what they would otherwise get silently wrong.

Cases of an independent bad-input sweep (issue 23), one test id per case: frame rates
that contradict the file or cannot be told, BVH and ASF/AMC text read wrongly, options
that were ignored or collapsed without a word, outputs that would overwrite the inputs,
and failures that ended in a traceback.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nnrls.cli import main
from nnrls.data import generate_ti, read_csv
from nnrls.data.asfamc import read_amc_lines, read_asf
from nnrls.data.readers import read_bvh_joints
from nnrls.data.windows import leads_from_ms

from .test_refusals import ASF

TINY_BVH = """HIERARCHY
ROOT hip
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT hand
  {
    OFFSET 0 OFFSET_Y 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: FRAMES
Frame Time: 0.0333333
"""


def bvh(path: Path, frames: int = 3, offset_y: str = "10", bom: bool = False) -> Path:
    text = TINY_BVH.replace("FRAMES", str(frames)).replace("OFFSET_Y", offset_y)
    text += "".join(f"{i} 0 0 0 0 0 0 0 0\n" for i in range(frames))
    path.write_text(("\ufeff" if bom else "") + text, encoding="utf-8")
    return path


def test_a_bvh_file_with_a_byte_order_mark_reads_as_without(tmp_path: Path) -> None:
    plain, _, _ = read_bvh_joints(bvh(tmp_path / "a.bvh"))
    marked, _, _ = read_bvh_joints(bvh(tmp_path / "b.bvh", bom=True))
    np.testing.assert_array_equal(plain, marked)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [({"frames": 0}, "holds no frames"), ({"offset_y": "nan"}, "OFFSET of joint hand")],
    ids=["no-frames", "nan-offset"],
)
def test_bvh_text_that_reads_wrongly_is_refused(
    tmp_path: Path, kwargs: dict[str, object], text: str
) -> None:
    with pytest.raises(ValueError, match=text):
        read_bvh_joints(bvh(tmp_path / "x.bvh", **kwargs))  # type: ignore[arg-type]


def test_amc_frame_numbers_must_count_up_by_one(tmp_path: Path) -> None:
    body = "".join(f"{k}\nroot 0 0 0 0 0 0\n" for k in (1, 2, 5, 6))
    (tmp_path / "t.amc").write_text(":FULLY-SPECIFIED\n:DEGREES\n" + body)
    with pytest.raises(ValueError, match=r"t\.amc, line 7: frame 5 where frame 3 is due"):
        read_amc_lines(tmp_path / "t.amc")


@pytest.mark.parametrize(
    ("edit", "text"),
    [
        ({"length 5": "length -2"}, "field length: must be >= 0"),
        ({"dof rx ry rz": "dof rx ry rw"}, r"field dof: unknown \['rw'\]"),
        ({"axis 0 0 0 XYZ": "axis 0 0 0 XYW"}, "field axis: the order must be X, Y and Z"),
    ],
    ids=["negative-length", "unknown-dof", "bad-axis-order"],
)
def test_asf_fields_that_cannot_be_turned_are_named(
    tmp_path: Path, edit: dict[str, str], text: str
) -> None:
    body = ASF  # a valid one-bone skeleton, edited
    for key, value in edit.items():
        assert key in body
        body = body.replace(key, value)
    (tmp_path / "s.asf").write_text(body)
    with pytest.raises(ValueError, match=text):
        read_asf(tmp_path / "s.asf")


def csv_with_t(path: Path, fps: float = 20.0, rows_per_trial: int | None = None) -> Path:
    df = generate_ti(trials_per_class=2, samples=30, seed=1).to_pandas()
    df["t"] = df["frame"] / fps
    if rows_per_trial is not None:
        df = df.groupby("trial").head(rows_per_trial)
    df.drop(columns=["label_name"]).to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    ("make", "fps", "err", "text"),
    [
        (lambda p: csv_with_t(p), 100.0, ValueError, "fps=100 was given but its t column says 20"),
        (lambda p: csv_with_t(p, rows_per_trial=1), None, ValueError, "too few to tell"),
        (lambda p: csv_with_t(p), 0.0, ValueError, "fps must be in"),
        (lambda p: csv_with_t(p), "30", TypeError, "fps must be a real number"),
        (lambda p: csv_with_t(p, fps=0.02), None, ValueError, "if it holds milliseconds"),
    ],
    ids=["fps-contradicts-t", "one-t-per-trial", "fps-zero", "fps-text", "t-in-ms"],
)
def test_a_frame_rate_is_never_assumed_or_ignored(
    tmp_path: Path, make: object, fps: object, err: type, text: str
) -> None:
    path = make(tmp_path / "d.csv")  # type: ignore[operator]
    with pytest.raises(err, match=text):
        read_csv(path, fps=fps)  # type: ignore[arg-type]


def test_lead_times_that_round_far_or_collapse_are_said() -> None:
    with pytest.warns(UserWarning, match="lead time 10 ms is 1 frame"):
        assert leads_from_ms([10], 20.0) == (1,)
    with pytest.warns(UserWarning, match="fall on the frames"):
        assert leads_from_ms([100, 120], 20.0) == (2,)


def one_line(capsys: pytest.CaptureFixture[str], text: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err), err
    assert err[-1].startswith("nnrls") and ": error: " in err[-1], err  # ours or argparse's
    assert text in err[-1], err


@pytest.fixture
def data_csv(tmp_path: Path) -> Path:
    df = generate_ti(trials_per_class=3, seed=3).to_pandas()
    path = tmp_path / "d.csv"
    df.drop(columns=["label_name", "t"]).to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["train", "--horizon", "3", "--lead-ms", "100"], "give --horizon or --lead-ms, not both"),
        (["train", "--folds", "1"], "at least 2"),
        (["train", "--joint", "Hand_R"], "--joint is for BVH and AMC files"),
        (["train", "--n-past", "1000", "--method", "kalman-cv"], "needs trials of at least 1003"),
        (["evaluate", "--seeds", "1", "1"], "--seeds repeats a seed"),
        (["evaluate", "--scheduler", "bogus"], "--scheduler must be local or"),
        (["train", "--lead-ms", "1e9"], "below 1e7"),
    ],
    ids=["horizon-and-lead-ms", "one-fold", "joint-on-csv", "n-past-too-long", "seeds-twice",
         "bad-scheduler", "lead-too-long"],
)  # fmt: skip
def test_options_that_were_ignored_are_refused(
    data_csv: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    text: str,
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    common = ["--data", str(data_csv), "--fps", "20", "--quick", "--out", str(tmp_path / "o")]
    try:
        code = main([*argv, *common])
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    assert code == 2
    one_line(capsys, text)
    assert not (tmp_path / "o").exists()


@pytest.fixture
def kalman_model(data_csv: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """kalman-cv trained on `data_csv` by the command line (a private cache)."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    model = tmp_path / "m.npz"
    assert main(["train", "--data", str(data_csv), "--fps", "20", "--method", "kalman-cv",
                 "--quick", "--quiet", "--out", str(model)]) == 0  # fmt: skip
    return model


def test_predict_never_writes_over_its_inputs(
    data_csv: Path, tmp_path: Path, kalman_model: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model = kalman_model
    data, saved = data_csv.read_bytes(), model.read_bytes()
    base = ["predict", "--model", str(model), "--data", str(data_csv), "--fps", "20"]
    assert main([*base, "--out", str(data_csv)]) == 2
    one_line(capsys, "is the --data input")
    assert main([*base, "--out", str(tmp_path / "f.csv"), "--save-model", str(model)]) == 2
    one_line(capsys, "is the --model input")
    assert data_csv.read_bytes() == data and model.read_bytes() == saved
    assert pd.read_csv(data_csv).columns[0] == "trial"


def test_benchmark_bounds_its_rounds_and_checks_its_output_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["benchmark", "--rounds", "1000000"]) == 2
    one_line(capsys, "--rounds is at most 10000")
    blocker = tmp_path / "afile"
    blocker.write_text("")
    assert main(["benchmark", "--rounds", "1", "--out", str(blocker / "b.json")]) == 2
    one_line(capsys, "lies under a file")


def test_predict_uses_the_models_rate_only_where_the_file_has_none(
    data_csv: Path, tmp_path: Path, kalman_model: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model = kalman_model  # trained at 20 fps
    capsys.readouterr()
    t10 = csv_with_t(tmp_path / "t10.csv", fps=10.0)  # its t column says 10 fps
    assert main(["predict", "--model", str(model), "--data", str(t10), "--quiet",
                 "--out", str(tmp_path / "f.csv")]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "at 10 fps, the model was trained at 20 fps" in err and "was given" not in err, err
    const = tmp_path / "const.csv"  # every frame impossible: nothing can be forecast
    pd.read_csv(data_csv).assign(x=0.0, y=0.0, z=0.0).to_csv(const, index=False)
    assert main(["predict", "--model", str(model), "--data", str(const), "--fps", "20",
                 "--out", str(tmp_path / "g.csv")]) == 2  # fmt: skip
    one_line(capsys, "no forecast could be made")
    assert not (tmp_path / "g.csv").exists()
    assert main(["predict", "--model", str(model), "--data", str(data_csv), "--fps", "20",
                 "--joint", "Hand_L", "--out", str(tmp_path / "h.csv")]) == 2  # fmt: skip
    one_line(capsys, "--joint is for BVH and AMC files")


def test_a_users_file_named_like_a_built_in_set_gets_no_paper_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    df = generate_ti(trials_per_class=3, seed=3).to_pandas()
    ti = tmp_path / "ti.csv"
    df.drop(columns=["label_name", "t"]).to_csv(ti, index=False)
    out = tmp_path / "res"
    assert main(["evaluate", "--data", str(ti), "--fps", "20", "--quick", "--no-figures",
                 "--quiet", "--methods", "const-velocity", "kalman-cv",
                 "--out", str(out)]) == 0  # fmt: skip
    assert "reported as 'ti-yours'" in capsys.readouterr().err
    table = (out / "table1.md").read_text()
    assert "ti-yours" in table and ": paper" not in table and "1.32" not in table


def test_folds_are_honoured_with_quick_and_a_missing_labels_file_is_named(
    data_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = [
        "train",
        "--data",
        str(data_csv),
        "--fps",
        "20",
        "--quick",
        "--out",
        str(tmp_path / "m"),
    ]
    assert main([*base, "--folds", "100"]) == 2
    one_line(capsys, "--folds 100 needs at least 100 trials")
    folder = tmp_path / "takes"
    folder.mkdir()
    (folder / "a.bvh").write_text(TINY_BVH.replace("FRAMES", "1").replace("OFFSET_Y", "1"))
    argv = ["train", "--data", str(folder), "--joint", "hand", "--labels", "nolabels.csv"]
    assert main([*argv, "--out", str(tmp_path / "m2")]) == 2
    one_line(capsys, "no such labels file: nolabels.csv")


def test_an_output_file_that_exists_is_replaced_with_a_note(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from nnrls.cli_user import check_output, note_replacing

    old = tmp_path / "model.npz"
    old.write_text("x")
    # a refused command says only why (no note that the file "will be replaced" first)
    assert main(["train", "--data", str(tmp_path / "none.csv"), "--out", str(old)]) == 2
    one_line(capsys, "none.csv")
    assert old.read_text() == "x"
    note_replacing(check_output(str(old), "--out"), "--out")
    assert "exists and is replaced" in capsys.readouterr().err
    note_replacing(check_output(str(tmp_path / "new.npz"), "--out"), "--out")
    assert capsys.readouterr().err == ""


def test_millimetre_data_is_refused_in_one_line_unless_the_unit_is_given(
    data_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """Positions in millimetres were fitted on the few frames left after most were
    trimmed as impossible (exit 0); now: one line naming --unit."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    df = pd.read_csv(data_csv)
    mm = tmp_path / "mm.csv"
    df.assign(x=df.x * 1000 + 500, y=df.y * 1000 + 500, z=df.z * 1000 + 900).to_csv(
        mm, index=False
    )
    base = ["train", "--data", str(mm), "--fps", "20", "--method", "kalman-cv", "--quick",
            "--quiet", "--out", str(tmp_path / "m.npz")]  # fmt: skip
    assert main(base) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # not a warning a trial before the refusal
    assert "6 of 6 trials" in err and "--unit 0.001" in err, err
    assert not (tmp_path / "m.npz").exists()
    assert main([*base, "--unit", "0.001"]) == 0


def test_a_model_fitted_at_one_rate_records_it_in_its_checked_state(kalman_model: Path) -> None:
    from nnrls.predictors import load_predictor

    assert load_predictor(kalman_model).fitted_fps == 20.0


def test_a_lead_time_longer_than_the_trials_is_refused_at_the_data_rate(
    data_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """Without --fps the check took the lead in frames as 3: a ZeroDivisionError in
    training."""
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    df = pd.read_csv(data_csv)
    timed = tmp_path / "t.csv"
    df.assign(t=df.frame / 20.0).to_csv(timed, index=False)
    assert main(["train", "--data", str(timed), "--quick", "--lead-ms", "100000", "--method",
                 "kalman-cv", "--quiet", "--out", str(tmp_path / "x.npz")]) == 2  # fmt: skip
    one_line(capsys, "needs trials of at least 2003 frames")


def test_a_csv_read_with_a_unit_is_cleaned_in_metres(tmp_path: Path) -> None:
    """--unit was applied after the impossible-frame check: millimetre data lost most
    frames even with --unit 0.001."""
    from nnrls.data.recordings import read_recordings

    df = generate_ti(trials_per_class=2, seed=3).to_pandas().drop(columns=["label_name"])
    mm = tmp_path / "mm.csv"
    df.assign(x=df.x * 1000, y=df.y * 1000, z=df.z * 1000).to_csv(mm, index=False)
    metres = read_recordings(tmp_path / "mm.csv", fps=20.0, unit=0.001).trajectories
    assert metres.n_frames == len(df)


def test_a_model_that_diverges_in_predict_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A model saved with lam2=0 (a constant gain, too large here) made predict end in a
    FilterDivergenceError traceback (and before that, wrote forecasts of 1e69 m)."""
    from nnrls.predictors import SemiAdaptivePredictor
    from tests.predictors.test_predictors import NET, TRAIN

    with pytest.warns(UserWarning, match="lam2=0"):
        pred = SemiAdaptivePredictor(NET, var_w=1e-4, lam2=0).fit(TRAIN)
    model = Path(pred.save(tmp_path / "lam0.npz"))
    data = tmp_path / "d.csv"
    TRAIN.to_pandas().drop(columns=["t"]).to_csv(data, index=False)
    out = tmp_path / "f.csv"
    assert main(["predict", "--model", str(model), "--data", str(data), "--fps", "20",
                 "--out", str(out)]) == 2  # fmt: skip
    one_line(capsys, "the model diverged on trial")
    assert not out.exists()
