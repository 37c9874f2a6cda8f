"""The command line."""

from __future__ import annotations

import pytest

from nnrls.cli import main
from nnrls.demo import run_demo


def test_demo_prints_scores(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    assert "horizon 1: RMSE" in out and "coverage" in out


def test_demo_is_seeded_and_sensible() -> None:
    a, b = run_demo(seed=3), run_demo(seed=3)
    assert (a.rmse_cm == b.rmse_cm).all()
    assert (a.rmse_cm < 2.0).all()  # centimetres, on a 2 mm-noise path
    assert (a.coverage95 > 0.7).all()


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "nnrls" in capsys.readouterr().out


def test_data_list_reports_missing_files(
    tmp_path: pytest.TempPathFactory,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("NNRLS_DATA", str(tmp_path))
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    assert main(["data", "list"]) == 0
    out = capsys.readouterr().out
    assert "tv         generated" in out and "kinect     missing" in out


def test_reproduce_command(data_dir: object, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "kinect"]) == 0
    out = capsys.readouterr().out
    assert "difference above 1e-10: never" in out
    assert "not reproducible window by window" in out
