"""The commands of ``nnrls`` (:mod:`nnrls.cli` parses; this module does the work).

Each ``cmd_<name>`` takes the parsed arguments and returns the exit code; heavy imports
happen inside, so that parsing and ``--help`` stay fast.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .cli import DOWNLOADABLE, REPRODUCIBLE, UsageError

__all__ = [
    "cmd_benchmark",
    "cmd_data",
    "cmd_demo",
    "cmd_evaluate",
    "cmd_methods",
    "cmd_predict",
    "cmd_reproduce",
    "cmd_train",
    "use_data_dir",
]


def use_data_dir(folder: str) -> None:
    """``--data-dir``: search `folder` for the data first (as ``NNRLS_DATA`` does)."""
    p = Path(folder).expanduser()
    if not p.is_dir():
        raise UsageError(f"--data-dir {folder}: no such folder")
    os.environ["NNRLS_DATA"] = str(p)


def _progress(args: argparse.Namespace) -> bool:
    """Progress bars: on a terminal, unless --quiet."""
    return not args.quiet and sys.stderr.isatty()


def _log(args: argparse.Namespace) -> Any:
    """Stage lines for a log (no terminal), nothing with --quiet."""
    if args.quiet:
        return None
    return lambda *a: print(*a, file=sys.stderr, flush=True)


def _check_cache() -> None:
    from .data.directory import cache_dir, probe_writable

    path = cache_dir()
    if path.exists() and not path.is_dir():
        raise UsageError(
            f"the cache folder {path} (NNRLS_CACHE) exists and is not a folder: set "
            "NNRLS_CACHE to a folder"
        )
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(
            f"the cache folder {path} (NNRLS_CACHE) lies under a file, {probe}: set "
            "NNRLS_CACHE to a folder"
        )
    try:
        probe_writable(path)
    except OSError as exc:
        raise UsageError(
            f"cannot write into the cache folder {path} (NNRLS_CACHE or ~/.cache/nnrls): "
            f"{exc.strerror or exc}"
        ) from exc


def _check_methods(methods: Sequence[str] | None) -> None:
    from .evaluation.body import BODY_METHODS
    from .evaluation.methods import METHODS

    bad = [m for m in methods or [] if m not in METHODS and m not in BODY_METHODS]
    if bad:
        raise UsageError(f"unknown methods {bad}; choose from {list(METHODS)} {BODY_METHODS[-2:]}")


# --------------------------------------------------------------------------- commands
def cmd_demo(args: argparse.Namespace) -> int:
    """``nnrls demo``."""
    from .demo import format_demo, run_demo

    print(
        "RLS-PAA on affine features of the last 3 positions (no network: the filter alone, "
        "no training), forecasting a generated path whose speed changes half-way:"
    )
    print(format_demo(run_demo(seed=args.seed)))
    return 0


def cmd_methods(args: argparse.Namespace) -> int:
    """``nnrls methods``."""
    from .evaluation.methods import METHODS, RECOMMENDED_METHOD

    for m in METHODS.values():
        tags = [t for t, on in (("recommended", m.name == RECOMMENDED_METHOD),
                                ("baseline", m.baseline)) if on]  # fmt: skip
        extra = f" [{', '.join(tags)}]" if tags else ""
        print(f"{m.name:<20} {m.description}{extra}")
    from .evaluation.body import BODY_DESCRIPTIONS

    print("\nwhole body (cmu-body, bandai-body):")
    for name, text in BODY_DESCRIPTIONS.items():
        print(f"{name:<20} {text}")
    print(f"\nThe recommended method is {RECOMMENDED_METHOD} (nnrls train's default).")
    return 0


def cmd_data(args: argparse.Namespace) -> int:
    """``nnrls data list|download``."""
    from .data import DATASETS, data_roots, dataset_files, registry
    from .data.directory import DataCorruptError, DataNotFoundError, download_report, find_file

    if args.action == "list":
        if args.datasets:
            raise UsageError(f"data list takes no data sets, got {args.datasets}")
        from .cli import EVALUATE_NAMES

        print("data roots searched: " + ", ".join(str(r) for r in data_roots()))
        every = dict(DATASETS)
        for name in EVALUATE_NAMES:  # the whole-body sets: every joint of a one-joint set's files
            base = name.removesuffix("-body")
            if name not in every and base in every:
                every[name] = f"every joint of the {base} files (whole-body forecasts)"
        width = max(len(n) for n in every)
        for name, text in every.items():
            files = dataset_files(name.removesuffix("-body") if name not in DATASETS else name)
            missing = []
            for rel in files:
                try:
                    find_file(rel)
                except (DataNotFoundError, DataCorruptError):
                    missing.append(rel)
            state = "generated" if not files else ("ready" if not missing else "missing")
            if not files:  # said once, in the state column
                text = text.removesuffix(" (generated)")
            print(f"  {name:<{width}} {state:<9} {text}")
            for rel in missing:
                print(f"  {'':<{width}} missing:  {rel}")
        return 0
    bad = [n for n in args.datasets if n not in DOWNLOADABLE]
    if bad:
        raise UsageError(f"data download: unknown data sets {bad}; choose from {DOWNLOADABLE}")
    _check_cache()
    reg = registry()
    files = (
        sorted({f for n in args.datasets for f in dataset_files(n)})
        if args.datasets
        else sorted(reg)
    )
    total = sum(reg[f].size for f in files)
    print(f"{len(files)} files, {total / 1e6:.1f} MB in all (files already here are kept)")
    rep = download_report(files, progress=_progress(args), keep_going=True)
    print(
        f"{len(rep.present)} already here, {len(rep.fetched)} downloaded "
        f"({rep.bytes_fetched / 1e6:.1f} MB), {len(rep.failed)} failed"
    )
    for rel, why in rep.failed:
        print(f"  failed: {rel}: {why}", file=sys.stderr)
    if rep.failed:
        print(
            "nnrls: error: some files could not be downloaded; if this machine is offline, "
            "copy the data folder here and pass --data-dir DIR",
            file=sys.stderr,
        )
        return 1
    return 0


def _data_checksums(datasets: Sequence[str]) -> dict[str, str]:
    from .data import dataset_files, registry

    reg = registry()
    out = {}
    for name in datasets:
        try:
            out.update({rel: reg[rel].sha256 for rel in dataset_files(name)})
        except ValueError:  # a user's file: not registered
            continue
    return out


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``nnrls evaluate``."""
    _check_methods(args.methods)
    _check_cache()
    if not str(args.out).strip():
        raise UsageError("--out must name a folder, got an empty string")
    cpus = os.cpu_count() or 1
    if args.jobs > 4 * cpus:
        raise UsageError(
            f"--jobs {args.jobs} is more than 4 per CPU (this machine has {cpus}); "
            f"use at most {4 * cpus}"
        )
    from .evaluation.report import check_writable

    user, files = {}, ()
    if args.data:
        from .cli_user import check_trials, read_user_data

        rec = read_user_data(args)
        ts, files = rec.trajectories, rec.files
        check_trials(ts, 3, "evaluate", args)
        for s in args.seeds or [args.seed]:
            if not len(ts.split(0.8, seed=s)[1]):
                raise UsageError(
                    f"evaluate splits whole trials of each label into training and test, and "
                    f"no label of {args.data} has two trials: give at least two recordings "
                    "of one label, or cut them into segments with --segment SECONDS"
                )
        from .data import list_datasets

        name = ts.name if ts.name not in list_datasets() else f"{ts.name}-yours"
        if name != ts.name:  # a user's ti.csv is not the paper's ti: no paper numbers
            print(f"nnrls: note: {args.data} is named like the built-in data set {ts.name!r}: "
                  f"its rows are reported as {name!r}", file=sys.stderr)  # fmt: skip
        user[name] = ts
    out = Path(args.out)
    existed = out.exists()
    try:
        check_writable(out)
    except OSError as exc:
        raise UsageError(str(exc)) from exc
    try:
        return _evaluate(args, out, user, files)
    except BaseException:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a failed or interrupted run leaves no empty output folder
        raise


def _evaluate(
    args: argparse.Namespace, out: Path, user: dict[str, Any], files: Sequence[Path]
) -> int:
    from .data.recordings import sha256

    datasets = args.datasets if args.datasets is not None else ([] if user else None)
    from .evaluation import evaluate
    from .evaluation.report import (
        format_console,
        format_planning,
        format_regret,
        horizon_table,
        write_reports,
    )
    from .evaluation.runner import PLANNING_MS

    started = time.time()
    log = _log(args)
    if args.quick and log:
        log("quick run: a few trials and 5 training epochs; the numbers are not the paper's")
    if user and datasets and log:
        log(f"data: {', '.join(user)} (yours) and the built-in {', '.join(datasets)}")
    from .cli_user import run_options
    from .evaluation.tasks import SchedulerError

    if args.scheduler not in (None, "local") and "://" not in args.scheduler:
        raise UsageError(
            f"--scheduler must be local or a scheduler's address (tcp://host:8786), got "
            f"{args.scheduler!r}"
        )
    try:
        result = evaluate(
            datasets,
            args.methods,
            args.protocols,
            jobs=args.jobs,
            seeds=args.seeds,
            scheduler=args.scheduler,
            lead_ms=args.lead_ms,
            planning_ms=None if (args.no_planning or user) else PLANNING_MS,
            data=user,
            progress=_progress(args),
            log=log,
            **run_options(args),
        )
    except SchedulerError as exc:
        raise UsageError(str(exc)) from exc
    if not result.info and result.body is None:
        print(
            "nnrls: error: nothing was evaluated: every data set was skipped (see above). "
            "Run `nnrls data download`, or give the data folder with --data-dir DIR.",
            file=sys.stderr,
        )
        return 1
    figures = None
    if not args.no_figures:
        try:
            from .plotting import save_figures

            def figures(folder: Path) -> list[Path]:
                return save_figures(result, folder, jobs=args.jobs)

        except ImportError:
            print("figures skipped: matplotlib is not installed (pip install 'nnrls[plot]')")
    manifest: dict[str, Any] = {
        "nnrls_version": __version__,
        "command": ["nnrls", *sys.argv[1:]],
        "seeds": list(result.seeds),
        "scheduler": args.scheduler,
        "jobs": args.jobs,
        "quick": args.quick,
        "datasets": list(result.info)
        + sorted({str(r["dataset"]) for r in (result.body.rows if result.body else [])}),
        "skipped": result.skipped,
        "data_files_sha256": {
            **_data_checksums(list(result.info)),
            **{str(f): sha256(f) for f in files},
        },
        "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)),
        "wall_seconds": round(time.time() - started, 3),
    }
    from .evaluation.estimate import add_overhead

    t_reports = time.perf_counter()
    paths = write_reports(result, out, figures=figures, manifest=manifest)
    add_overhead(quick=bool(args.quick), seconds=time.perf_counter() - t_reports)
    print()
    print(format_console(result))
    if result.info:
        print()
        print("MSEE (cm^2) per lead time in frames, causal protocol (every method: horizons.csv):")
        print(horizon_table(result, recommended_only=True).round(3).to_string())
        print()
        print("95% ellipsoid coverage per horizon, causal protocol:")
        print(horizon_table(result, "coverage95", recommended_only=True).round(3).to_string())
    if result.planning is not None:
        print()
        print(format_planning(result))
    regret = format_regret(result)
    if regret:
        print()
        print(regret)
    if result.body is not None:
        from .evaluation.report import body_table

        print()
        print("Whole body (cmu-body: 31 joints at 120 Hz; bandai-body: 22 joints at 30 fps):")
        print("MPJPE (cm) and coverage per horizon in frames (body.csv):")
        print(body_table(result).round(3).to_string())
    for name, info in result.info.items():
        state = "loaded from cache" if info.networks_cached else "trained"
        print(
            f"{name}: {info.train_trials} training / {info.test_trials} test trials, "
            f"networks {state} in {info.seconds_networks:.1f} s"
        )
    print(f"wrote {len(paths)} files to {out} in {result.seconds:.1f} s")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``nnrls reproduce``."""
    import json

    from .data.directory import DataCorruptError, DataNotFoundError
    from .evaluation.reproduce import format_reproduction, records, reproduce
    from .evaluation.reproduce_id import format_identifier, reproduce_identifier

    bad = [n for n in args.datasets or [] if n not in REPRODUCIBLE]
    if bad:
        raise UsageError(
            f"reproduce: {bad} cannot be reproduced window by window; choose from "
            f"{REPRODUCIBLE} (the authors stored no input windows for tv and ti)"
        )
    names = args.datasets or REPRODUCIBLE
    if args.json:
        try:
            print(json.dumps(records(names), indent=2))
        except (DataNotFoundError, DataCorruptError) as exc:
            print(f"nnrls: error: {exc}", file=sys.stderr)
            return 1
        return 0
    print(
        "RLS-PAA, the authors' setting: their pretrained network, theta0 = 0, F0 = 1e4 I, "
        "lam1 = 0.998, lam2 = 1,\nwindows of their training file in order without reset, "
        "errors recorded after the update with the same target."
    )
    code = 0
    for name in names:
        try:
            print(format_reproduction(reproduce(name)))
            print(format_identifier(reproduce_identifier(name)))
        except (DataNotFoundError, DataCorruptError) as exc:
            print(f"skipped {name}: {exc}")
            code = 1
    print(
        "Identifier: two settings differ from the authors' code as written, because only "
        "they reproduce the stored runs:\n  the freeze threshold is 3, not the 0.2 of "
        "id.m (with 0.2, 8,738 CMU steps freeze and the errors part);\n  an empty Kinect "
        "time_train cell counts as 0 frames (the offset moves back 5), not 1 as stored."
    )
    print(
        "tv, ti: not reproducible window by window: the authors stored their outputs "
        "but not the input windows or labels."
    )
    return code


def cmd_train(args: argparse.Namespace) -> int:
    """``nnrls train``: networks of built-in sets, or a predictor fitted on --data."""
    from .cli import DATASET_NAMES

    if args.data is None:
        if not args.datasets:
            raise UsageError("train needs built-in data sets or --data FILE --out MODEL")
        bad = [d for d in args.datasets if d not in DATASET_NAMES]
        if bad:
            raise UsageError(f"train: unknown data sets {bad}; choose from {DATASET_NAMES}")
        if args.out is not None:
            raise UsageError("--out goes with --data (built-in sets' networks are cached)")
        _check_cache()
        from .data import load_dataset, prepare
        from .evaluation.methods import train_networks

        for name in args.datasets:
            train, _ = load_dataset(name, seed=args.seed)
            nets = train_networks(
                name,
                prepare(train),
                epochs=args.epochs,
                seed=args.seed,
                progress=_progress(args),
                n_past=args.n_past,
                horizon=args.horizon,
            )
            state = "loaded from the cache" if nets.cached else "trained and cached"
            print(
                f"{name}: networks {state} (final loss "
                f"{nets.rls.meta.get('final_loss', float('nan')):.3g})"
            )
        return 0
    if args.datasets:
        raise UsageError("give built-in data sets or --data, not both")
    if args.out is None:
        raise UsageError("--data needs --out MODEL (where to write the fitted predictor)")
    _check_methods([args.method])
    _check_cache()
    from .cli_user import fit_user_data

    return fit_user_data(args, _log(args), _progress(args))


def cmd_predict(args: argparse.Namespace) -> int:
    """``nnrls predict``: forecasts of a saved predictor over --data, frame by frame."""
    from .cli_user import cmd_predict as run

    return run(args)


def cmd_benchmark(args: argparse.Namespace) -> int:
    """``nnrls benchmark``: the step table (:mod:`nnrls.bench`)."""
    from .bench import format_table, run_step_benchmark, write_json
    from .cli_user import check_output, note_replacing

    if args.rounds > 10_000:
        raise UsageError(
            f"--rounds is at most 10000 (each takes about a second), got {args.rounds}"
        )
    out = check_output(args.out, "--out") if args.out else None
    us = run_step_benchmark(rounds=args.rounds, progress=_progress(args))
    print(format_table(us))
    if out is not None:
        note_replacing(out, "--out")
        print(f"wrote {write_json(us, out, rounds=args.rounds)}")
    return 0
