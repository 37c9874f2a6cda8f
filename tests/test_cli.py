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
