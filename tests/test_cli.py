"""The command line."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from nnrls.cli import main
from nnrls.demo import run_demo


def test_demo_prints_scores(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    res = run_demo(seed=2)
    assert "horizon 1: RMSE" in out and "as it is" in out and "calibrated" in out
    for h in range(3):  # the printed shares are the measured ones
        assert f"{100 * res.coverage95[h]:5.1f} % as it is" in out
        assert f"{100 * res.calibrated95[h]:5.1f} % calibrated" in out


def test_demo_is_seeded_and_sensible() -> None:
    a, b = run_demo(seed=3), run_demo(seed=3)
    assert (a.rmse_cm == b.rmse_cm).all()
    assert (a.rmse_cm < 2.0).all()  # centimetres, on a 2 mm-noise path
    assert (a.coverage95 > 0.7).all()
    # the calibrated "95 %" ellipsoids hold about 95 % (the raw MSEE ones under 90 %)
    assert (np.abs(a.calibrated95 - 0.95) < 0.03).all() and (a.coverage95 < 0.9).all()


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
    rows = {line.split()[0]: line for line in out.splitlines()[1:] if line.startswith("  ")}
    assert rows["tv"].split()[1] == "generated" and rows["kinect"].split()[1] == "missing"
    starts = {line.index(line.split()[1]) for n, line in rows.items() if n != "missing:"}
    assert len(starts) == 1, out  # one column for the state, whatever the name's length


def test_reproduce_command(data_dir: object, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce"]) == 0  # both by default
    assert "cmu:" in capsys.readouterr().out
    assert main(["reproduce", "kinect"]) == 0
    out = capsys.readouterr().out
    assert "difference above 1e-10: never" in out
    assert "not reproducible window by window" in out


def test_reproduce_json_gives_its_units(
    data_dir: object, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    assert main(["reproduce", "kinect", "--json"]) == 0
    recs = json.loads(capsys.readouterr().out)
    assert {r["algorithm"] for r in recs} == {"rls-paa", "identifier"}
    for r in recs:
        assert r["diff_unit"] == "m" and r["msee_unit"] == "cm^2"
        assert r["max_abs_diff"] < 1e-4 and r["rows_above_1e-4"] == 0


BAD_COMMANDS = [
    ["evaluate", "--jobs", "0"],
    ["evaluate", "--seed", "-1"],
    ["evaluate", "--jobs", "two"],
    ["train", "ti", "--epochs", "0"],
    ["train", "ti", "--epochs", "-1"],
    ["train", "bogus"],
    ["reproduce", "bogus"],
    ["reproduce", "tv"],
    ["data", "download", "bogus"],
    ["benchmark", "bogus"],
    ["evaluate", "--datasets", "nothing"],
    ["evaluate", "--data", "x.csv", "--dat", "y"],
    ["demo", "--seed", "x"],
]


@pytest.mark.parametrize("argv", BAD_COMMANDS, ids=" ".join)
def test_bad_values_exit_2_with_a_message(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = int(exc.code or 0)
    assert code == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err


def test_environment_and_output_problems_are_found_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    monkeypatch.setenv("NNRLS_CACHE", str(afile / "cache"))
    assert main(["evaluate", "--quick", "--datasets", "ti"]) == 2
    assert "lies under a file" in capsys.readouterr().err
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    assert main(["evaluate", "--quick", "--datasets", "ti", "--out", str(afile)]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_nothing_to_do_exits_non_zero_with_the_remedy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("NNRLS_DATA", str(tmp_path / "none"))
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path / "cache"))
    code = main(
        [
            "evaluate",
            "--quick",
            "--datasets",
            "kinect",
            "--quiet",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 1
    assert "nnrls data download" in capsys.readouterr().err


def test_data_list_into_a_closed_pipe_ends_quietly(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    read, write = os.pipe()
    os.close(read)  # the reader (``head``) has gone away
    with os.fdopen(write, "w", buffering=1) as closed:
        monkeypatch.setattr(sys, "stdout", closed)
        assert main(["data", "list"]) == 0
        monkeypatch.undo()


def test_help_imports_nothing_heavy() -> None:
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from nnrls.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('torch', 'scipy', 'pandas', 'matplotlib', 'numba', 'sklearn')"
        " if m in sys.modules]\n"
        "print('HEAVY:' + ','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "HEAVY:"


def test_every_option_has_help_text() -> None:
    import argparse

    from nnrls.cli import build_parser

    missing = []
    parsers = [("nnrls", build_parser())]
    while parsers:
        name, p = parsers.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                parsers += [(f"{name} {n}", sp) for n, sp in action.choices.items()]
            elif not isinstance(action, argparse._HelpAction) and not action.help:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, missing


@pytest.mark.parametrize("module", ["nnrls", "nnrls.cli"])
def test_python_dash_m_ends_a_user_error_in_one_line(module: str, tmp_path: Path) -> None:
    """``python -m nnrls`` and ``python -m nnrls.cli`` handle a user's error as the
    ``nnrls`` script does: one line, exit status 2, no traceback."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", module, "train", "--data", str(tmp_path / "none.csv"),
         "--out", str(tmp_path / "m.npz")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert "no such data file" in done.stderr
