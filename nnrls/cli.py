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
