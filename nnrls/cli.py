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
