"""The ``nnrls`` command line.

Every command validates its arguments before doing any work: a bad value is a one-line
message and exit status 2 (argparse's convention); a run that cannot do anything (all
data missing) exits 1 with the remedy; Ctrl-C exits 130, leaving no half-written output.
Progress bars appear on a terminal only (a log gets one line per stage); ``--quiet``
turns both off. The parser imports nothing heavy, so ``nnrls --help`` is quick.

Environment variables: ``NNRLS_DATA`` (a folder with the data, searched first; the same
as ``--data-dir``) and ``NNRLS_CACHE`` (networks, selections, parsed BVH takes and
downloads; default ``~/.cache/nnrls``).
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from . import __version__

DATASET_NAMES = ["tv", "ti", "kinect", "cmu-paper", "cmu", "bandai"]
REPRODUCIBLE = ["kinect", "cmu"]
DOWNLOADABLE = ["kinect", "cmu-paper", "cmu", "bandai"]
#: What ``nnrls evaluate`` scores: the one-joint sets and the whole body (31 CMU joints).
EVALUATE_NAMES = [*DATASET_NAMES, "cmu-body", "bandai-body"]

__all__ = ["UsageError", "build_parser", "main"]


class UsageError(Exception):
    """A bad value found after parsing: reported like argparse's errors (exit 2)."""


def _int_type(minimum: int, what: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
        return value

    return parse


def positive_float(text: str) -> float:
    """A finite float above 0 (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be positive and finite, got {text}")
    return value


positive_int = _int_type(1, "at least 1")
fold_count = _int_type(2, "at least 2 (one fold to fit, one to score)")
nonnegative_int = _int_type(0, "at least 0")

ENV_HELP = (
    "environment: NNRLS_DATA (a data folder searched first; --data-dir sets it), "
    "NNRLS_CACHE (networks, selections, parsed takes, downloads; default ~/.cache/nnrls)"
)


def positive_ms(text: str) -> float:
    """A positive number of milliseconds."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected milliseconds, got {text!r}") from None
    if not (v > 0 and v < 1e7):
        raise argparse.ArgumentTypeError(
            f"expected milliseconds above 0 and below 1e7 (under 3 hours), got {text!r}"
        )
    return v


def lead_ms_option(parser: argparse.ArgumentParser, prefix: str = "") -> None:
    """The ``--lead-ms`` option: lead times in milliseconds."""
    parser.add_argument(
        "--lead-ms",
        type=positive_ms,
        nargs="+",
        default=None,
        metavar="MS",
        help=f"{prefix}lead times in milliseconds (e.g. 100 250 500 1000), each converted to "
        "the nearest frame at the data's frame rate",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``nnrls`` (exposed for the docs and the tests)."""
    parser = argparse.ArgumentParser(
        prog="nnrls",
        description="Online human motion prediction with semi-adaptable neural networks.",
        epilog=ENV_HELP,
        allow_abbrev=False,
    )
    parser.add_argument("--version", action="version", version=f"nnrls {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_, allow_abbrev=False)
        p.add_argument("--quiet", action="store_true", help="no progress bars or stage lines")
        p.set_defaults(command=name)
        return p

    def data_dir(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--data-dir", default=None, metavar="DIR", help="folder with the data (NNRLS_DATA)"
        )

    def user_data(
        p: argparse.ArgumentParser, required: bool = False, segments: bool = True
    ) -> None:
        p.add_argument(
            "--data",
            required=required,
            metavar="PATH",
            help="your recordings: a CSV in the long format (trial, frame, x, y, z, label "
            "and optionally t), a BVH file, an ASF/AMC take, or a folder of them (see the docs)",
        )
        p.add_argument(
            "--fps",
            type=positive_float,
            default=None,
            help="frame rate of a CSV without t or of AMC files (BVH files state theirs; "
            "predict takes the model's when not given)",
        )
        p.add_argument(
            "--resample",
            action="store_true",
            help="resample unevenly timed trials to their median rate (else they are refused)",
        )
        p.add_argument("--joint", default=None, help="the joint of BVH or ASF/AMC files to use")
        p.add_argument(
            "--labels",
            default=None,
            metavar="CSV|PATTERN",
            help="labels of BVH/AMC files: a CSV with columns file, label, or a regular "
            "expression whose first group in the file name is the label (default: one label)",
        )
        p.add_argument(
            "--unit",
            type=positive_float,
            default=None,
            help="metres per unit of the file's positions (default: 1 for CSV, 0.01 for BVH)",
        )
        if not segments:  # predict runs whole recordings
            p.set_defaults(segment=None)
            return
        p.add_argument(
            "--segment",
            type=positive_float,
            default=None,
            metavar="SECONDS",
            help="cut each recording into segments of SECONDS (to fit one long recording)",
        )

    demo = add("demo", "adaptive forecast of a generated path by RLS-PAA on affine features")
    demo.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")

    ev = add("evaluate", "score every method on the data sets and print Table I")
    data_dir(ev)
    ev.add_argument(
        "--datasets",
        nargs="+",
        choices=EVALUATE_NAMES,
        default=None,
        help="built-in data sets (default: all eight; cmu-body and bandai-body are the whole "
        "body, 31 CMU and 22 Bandai-Namco joints; "
        "none when --data is given)",
    )
    user_data(ev)
    ev.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="methods to run (default: all; `nnrls methods` lists them)",
    )
    ev.add_argument(
        "--protocols",
        nargs="+",
        choices=["causal", "apriori", "aposteriori"],
        default=["causal", "apriori", "aposteriori"],
        help="protocols (the paper's two run for the adaptive networks only)",
    )
    ev.add_argument("--out", default="nnrls-results", help="output folder (default nnrls-results)")
    ev.add_argument(
        "--quick", action="store_true", help="a few trials, 5 epochs: a check, not the numbers"
    )
    ev.add_argument("--jobs", type=positive_int, default=1, help="parallel processes (default 1)")
    ev.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    ev.add_argument(
        "--seeds",
        nargs="+",
        type=nonnegative_int,
        default=None,
        help="run once per seed; results.csv gets a seed column, tables mean and sd",
    )
    ev.add_argument(
        "--scheduler",
        default=None,
        help="run the tasks on dask.distributed: 'local' (a LocalCluster of --jobs workers) "
        "or a scheduler address (tcp://host:8786)",
    )
    ev.add_argument(
        "--folds",
        type=fold_count,
        default=None,
        help="folds of whole training trials of the cross-validated selection (default 3; "
        "2 with --quick)",
    )
    ev.add_argument("--n-past", type=positive_int, default=3, help="history N (default 3)")
    ev.add_argument(
        "--horizon",
        type=positive_int,
        default=None,
        help="horizon M in frames: lead times 1..M (default 3; 3 frames are 100 ms at 30 fps, "
        "25 ms at 120 Hz)",
    )
    lead_ms_option(ev, "instead of --horizon; ")
    ev.add_argument(
        "--no-planning",
        action="store_true",
        help="skip the planning lead-time study (100, 250, 500, 1000 ms on kinect, cmu and "
        "bandai) that the default run adds",
    )
    ev.add_argument("--no-figures", action="store_true", help="write the tables only")

    rep = add("reproduce", "compare with the authors' stored RLS-PAA and identifier runs")
    data_dir(rep)
    rep.add_argument(
        "datasets", nargs="*", default=None, help=f"any of {REPRODUCIBLE} (default: both)"
    )
    rep.add_argument(
        "--json", action="store_true", help="print one JSON record per stored run instead"
    )

    tr = add(
        "train",
        "train the networks of built-in data sets, or fit the recommended predictor on your "
        "data (--data FILE --out model.npz)",
    )
    data_dir(tr)
    tr.add_argument(
        "datasets", nargs="*", default=[], help=f"built-in data sets, any of {DATASET_NAMES}"
    )
    user_data(tr)
    tr.add_argument(
        "--out", default=None, metavar="MODEL", help="where to write the fitted predictor"
    )
    tr.add_argument(
        "--method",
        default="mix-cv",
        help="the method to fit on --data (default mix-cv; `nnrls methods` lists them)",
    )
    tr.add_argument(
        "--quick", action="store_true", help="5 epochs and 2 folds: a check, not a model"
    )
    tr.add_argument("--epochs", type=positive_int, default=None, help="training epochs (100)")
    tr.add_argument(
        "--jobs", type=positive_int, default=1, help="parallel processes for --data (default 1)"
    )
    tr.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    tr.add_argument("--folds", type=fold_count, default=None,
                    help="selection folds (default 3; 2 with --quick)")  # fmt: skip
    tr.add_argument("--n-past", type=positive_int, default=3, help="history N (default 3)")
    tr.add_argument(
        "--horizon",
        type=positive_int,
        default=None,
        help="horizon M in frames: lead times 1..M (default 3)",
    )
    lead_ms_option(tr, "instead of --horizon; ")

    pr = add("predict", "run a fitted predictor frame by frame over your trials")
    pr.add_argument("--model", required=True, help="a file written by `nnrls train --out`")
    user_data(pr, required=True, segments=False)
    pr.add_argument(
        "--out", required=True, metavar="CSV", help="forecasts: trial, frame, t, horizon, "
        "lead_ms, x, y, z, cov_xx, cov_xy, cov_xz, cov_yy, cov_yz, cov_zz; `frame` is the "
        "frame k the forecast is made at (the file's frame number; t: its time in seconds, "
        "the file's t column where it has one), for frame k + horizon (lead_ms: "
        "horizon in milliseconds); "
        "trials run in the file's order (a model with reset=keep or 'label' parts, as "
        "mix-cv's weights and calibration, carries their state from one trial to the next; "
        "train says which)",
    )  # fmt: skip
    pr.add_argument(
        "--save-model",
        default=None,
        metavar="MODEL",
        help="also write the predictor with its adapted state after the run",
    )

    me = add("methods", "list the methods of `nnrls evaluate`")
    del me

    be = add("benchmark", "time one RLS-PAA step every way we have (and write JSON)")
    be.add_argument("--out", default=None, metavar="FILE", help="JSON file (default: print only)")
    be.add_argument("--rounds", type=positive_int, default=15, help="interleaved rounds")

    data = add("data", "list the data sets, or download their files")
    data_dir(data)
    data.add_argument("action", choices=["list", "download"], help="list or download")
    data.add_argument(
        "datasets",
        nargs="*",
        help=f"data sets to download, any of {DOWNLOADABLE} (default: every file: data, "
        "the authors' weights and stored results)",
    )
    return parser


def _check_combinations(args: argparse.Namespace) -> None:
    """Options that are valid alone but not together (UsageError), and the defaults that
    depend on them."""
    if getattr(args, "lead_ms", None) and getattr(args, "horizon", None) is not None:
        raise UsageError("give --horizon or --lead-ms, not both (--lead-ms replaces --horizon)")
    if hasattr(args, "horizon") and args.horizon is None:
        args.horizon = 3  # the paper's M
    if getattr(args, "seeds", None) and len(set(args.seeds)) < len(args.seeds):
        raise UsageError(f"--seeds repeats a seed ({args.seeds}): each seed runs once")


def _divergence() -> type[Exception]:
    """FilterDivergenceError, imported only when an exception is matched against it."""
    from .filters.errors import FilterDivergenceError

    return FilterDivergenceError


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nnrls`` with `argv` (default: the process's arguments); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        _check_combinations(args)
        from . import cli_commands

        if getattr(args, "data_dir", None):
            cli_commands.use_data_dir(args.data_dir)
        command: Callable[[argparse.Namespace], int] = getattr(cli_commands, "cmd_" + args.command)
        code: int = command(args)
        sys.stdout.flush()
    except UsageError as exc:
        print(f"nnrls: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``nnrls data list | head``): end quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except _divergence() as exc:  # a run that cannot go on: one line, not a traceback
        print(f"nnrls: error: {exc}", file=sys.stderr)
        return 1
    finally:
        warnings.showwarning = shown
    return code


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    """Warnings as one line for a user, without the source line."""
    print(f"nnrls: warning: {message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    # ``python -m nnrls.cli``: run the module as imported (nnrls.cli), not this copy,
    # so that the errors the commands raise are the classes main() catches
    from nnrls.cli import main as _main

    raise SystemExit(_main())
