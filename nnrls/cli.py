"""The ``nnrls`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from . import __version__


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import format_demo, run_demo

    print(format_demo(run_demo(seed=args.seed)))
    return 0


def _cmd_data(args: argparse.Namespace) -> int:
    from .data import DATASETS, data_roots, dataset_files, download
    from .data.directory import DataCorruptError, DataNotFoundError, DownloadError, find_file

    if args.action == "list":
        print("data roots searched: " + ", ".join(str(r) for r in data_roots()))
        for name, text in DATASETS.items():
            files = dataset_files(name)
            missing = []
            for rel in files:
                try:
                    find_file(rel)
                except (DataNotFoundError, DataCorruptError):
                    missing.append(rel)
            state = "generated" if not files else ("ready" if not missing else "missing")
            print(f"  {name:<10} {state:<9} {text}")
            for rel in missing:
                print(f"             missing: {rel}")
        return 0
    names = args.datasets or [n for n in DATASETS if dataset_files(n)]
    files = sorted({f for n in names for f in dataset_files(n)})
    try:
        for path in download(files, progress=True):
            print(f"ok  {path}")
    except DownloadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .evaluation import evaluate, format_table1, write_reports
    from .evaluation.report import horizon_table

    if args.quick:
        print(
            "quick run: a few trials and 5 training epochs; the numbers are not the "
            "paper's setting"
        )
    result = evaluate(
        args.datasets,
        args.methods,
        args.protocols,
        quick=args.quick,
        jobs=args.jobs,
        seed=args.seed,
        progress=not args.no_progress,
    )
    out = Path(args.out)
    paths = write_reports(result, out)
    figures: list[Path] = []
    if not args.no_figures:
        try:
            from .plotting import save_figures

            figures = save_figures(result, out / "figures")
        except ImportError:
            print("figures skipped: matplotlib is not installed (pip install 'nnrls[plot]')")
    print()
    print(format_table1(result))
    print()
    print("MSEE (cm^2) per horizon, causal protocol:")
    print(horizon_table(result).round(2).to_string())
    print()
    print("95% ellipsoid coverage per horizon, causal protocol:")
    print(horizon_table(result, "coverage95").round(3).to_string())
    for name, info in result.info.items():
        state = "loaded from cache" if info.networks_cached else "trained"
        print(
            f"{name}: {info.train_trials} training / {info.test_trials} test trials, "
            f"networks {state} in {info.seconds_networks:.1f} s"
        )
    print(
        f"wrote {len(paths)} tables and {len(figures)} figure files to {out} "
        f"in {result.seconds:.1f} s"
    )
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .data.directory import DataCorruptError, DataNotFoundError
    from .evaluation.reproduce import format_reproduction, reproduce

    print(
        "The authors' setting: their pretrained network, theta0 = 0, F0 = 1e4 I, "
        "lam1 = 0.998, lam2 = 1,\nwindows of their training file in order without reset, "
        "errors recorded after the update with the same target."
    )
    code = 0
    for name in args.datasets:
        try:
            print(format_reproduction(reproduce(name)))
        except (DataNotFoundError, DataCorruptError) as exc:
            print(f"skipped {name}: {exc}")
            code = 1
    print(
        "tv, ti: not reproducible window by window: the authors stored their outputs "
        "but not the input windows or labels."
    )
    return code


def _cmd_train(args: argparse.Namespace) -> int:
    from .data import load_dataset
    from .evaluation.methods import prepare, train_networks

    for name in args.datasets:
        train, _ = load_dataset(name, seed=args.seed)
        nets = train_networks(
            name, prepare(train), epochs=args.epochs, seed=args.seed, progress=True
        )
        state = "loaded from the cache" if nets.cached else "trained and cached"
        print(
            f"{name}: networks {state} (final loss "
            f"{nets.rls.meta.get('final_loss', float('nan')):.3g})"
        )
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    import runpy
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "benchmarks"
    scripts = sorted(root.glob("bench_*.py")) if root.is_dir() else []
    if not scripts:
        print("benchmarks/ not found: run from a source checkout", file=sys.stderr)
        return 1
    for script in scripts:
        if args.only and script.stem not in args.only:
            continue
        print(f"== {script.name}")
        argv = sys.argv
        sys.argv = [str(script)]
        try:
            runpy.run_path(str(script), run_name="__main__")
        except SystemExit as exc:
            if exc.code not in (0, None):
                return int(exc.code) if isinstance(exc.code, int) else 1
        finally:
            sys.argv = argv
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``nnrls`` (exposed for the docs and the tests)."""
    parser = argparse.ArgumentParser(
        prog="nnrls",
        description="Online human motion prediction with semi-adaptable neural networks.",
    )
    parser.add_argument("--version", action="version", version=f"nnrls {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="adaptive forecast of a generated trajectory")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    demo.set_defaults(func=_cmd_demo)
    from .data import list_datasets
    from .evaluation.methods import METHODS

    ev = sub.add_parser("evaluate", help="score every method on the data sets (Table I)")
    ev.add_argument("--datasets", nargs="+", choices=list_datasets(), default=None)
    ev.add_argument("--methods", nargs="+", choices=list(METHODS), default=None)
    ev.add_argument(
        "--protocols",
        nargs="+",
        choices=["causal", "apriori", "aposteriori"],
        default=["causal", "apriori", "aposteriori"],
    )
    ev.add_argument("--out", default="nnrls-results", help="output folder")
    ev.add_argument("--quick", action="store_true", help="a few trials, 5 epochs (< 1 min)")
    ev.add_argument("--jobs", type=int, default=1, help="parallel jobs (joblib)")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--no-figures", action="store_true")
    ev.add_argument("--no-progress", action="store_true")
    ev.set_defaults(func=_cmd_evaluate)
    rep = sub.add_parser("reproduce", help="compare with the authors' stored RLS-PAA runs")
    rep.add_argument("datasets", nargs="*", default=["kinect", "cmu"], help="kinect, cmu")
    rep.set_defaults(func=_cmd_reproduce)
    tr = sub.add_parser("train", help="train (or load from the cache) the networks")
    tr.add_argument("datasets", nargs="+", choices=list_datasets())
    tr.add_argument("--epochs", type=int, default=None)
    tr.add_argument("--seed", type=int, default=0)
    tr.set_defaults(func=_cmd_train)
    be = sub.add_parser("benchmark", help="run benchmarks/ and print their tables")
    be.add_argument("only", nargs="*", help="benchmark names, e.g. bench_filter")
    be.set_defaults(func=_cmd_benchmark)
    data = sub.add_parser("data", help="list the data sets, or download their files")
    data.add_argument("action", choices=["list", "download"])
    data.add_argument("datasets", nargs="*", help="data sets to download (default: all)")
    data.set_defaults(func=_cmd_data)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``nnrls`` command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
