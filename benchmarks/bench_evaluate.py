"""The evaluation's wall time, its stages and its peak memory (not a timed test).

Run ``python benchmarks/bench_evaluate.py [--jobs 2] [--cold] [--datasets ...]``. Runs
:func:`nnrls.evaluation.evaluate` as ``nnrls evaluate`` does (every default data set and
method, the planning lead times included unless ``--no-planning``, compiled RLS-PAA when
numba is there) and prints:

* the wall time, with the model cache warm (``NNRLS_CACHE`` as set) or, with
  ``--cold``, a new empty cache (networks trained again);
* the task seconds by stage (networks, shared Kalman fits, each method), summed over
  data sets: the CPU work, whatever the number of workers;
* the peak memory of the process and its workers together (resident set sizes summed,
  sampled every 0.2 s; needs psutil, which dask brings).

With ``--write-costs`` the run's stage costs (the cost book it records, see
:mod:`nnrls.evaluation.estimate`) are merged into the book shipped with the package,
``nnrls/evaluation/reference_costs.csv``: how that file is made (a cold and a warm run,
quick and full, on a 2-core machine).

With ``--workers 1 2`` it runs once per number of workers on a Dask cluster of that
many single-threaded worker processes (``--scheduler local``, or ``--scheduler
tcp://host:port`` of a cluster you started, whose workers are then counted) and prints
the scaling table: workers, wall time, task seconds, speed-up and efficiency (task
seconds over workers times wall), so that the gain of more workers can be predicted
(the wall time is at least the task seconds over the workers, and at least the longest
task).

Writes the numbers as JSON. Needs the data (``NNRLS_DATA``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import nnrls.evaluation
from nnrls.data import list_datasets
from nnrls.data.directory import cache_dir
from nnrls.evaluation import evaluate
from nnrls.evaluation.body import BODY_DATASETS
from nnrls.evaluation.estimate import merge_books
from nnrls.evaluation.runner import PLANNING_MS

#: The stage costs shipped with nnrls (the time estimate of a machine that has measured
#: nothing yet).
REFERENCE = Path(nnrls.evaluation.__file__).with_name("reference_costs.csv")


class PeakMemory:
    """Samples the summed RSS of this process and its descendants in a thread."""

    def __init__(self, every: float = 0.2) -> None:
        self.every = every
        self.peak = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _sample(self) -> None:
        import psutil

        me = psutil.Process()
        while not self._stop.is_set():
            total = 0
            try:
                procs = [me, *me.children(recursive=True)]
            except psutil.Error:
                procs = [me]
            for p in procs:
                with contextlib.suppress(psutil.Error):
                    total += p.memory_info().rss
            self.peak = max(self.peak, total)
            self._stop.wait(self.every)

    def __enter__(self) -> PeakMemory:
        try:
            import psutil  # noqa: F401
        except ImportError:
            return self
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def run(
    datasets: list[str],
    jobs: int,
    cold: bool,
    scheduler: str | None = None,
    quick: bool = False,
    write_costs: bool = False,
    planning: bool = True,
) -> dict[str, Any]:
    """One evaluation; its wall time, stage seconds and peak memory."""
    with tempfile.TemporaryDirectory() as tmp:
        saved = os.environ.get("NNRLS_CACHE")
        if cold:
            os.environ["NNRLS_CACHE"] = tmp
        try:
            with PeakMemory() as mem:
                t0 = time.perf_counter()
                res = evaluate(
                    datasets,
                    jobs=jobs,
                    scheduler=scheduler,
                    quick=quick,
                    planning_ms=PLANNING_MS if planning else None,
                    progress=True,
                    log=lambda *_: None,
                )
                wall = time.perf_counter() - t0
            if write_costs:  # this run's stage costs into the book shipped with nnrls
                merge_books(REFERENCE, cache_dir() / "costs.csv")
        finally:
            if cold:
                if saved is None:
                    os.environ.pop("NNRLS_CACHE", None)
                else:
                    os.environ["NNRLS_CACHE"] = saved
    stages = res.timings.groupby("stage").seconds.sum().sort_values(ascending=False)
    return {
        "datasets": datasets,
        "jobs": jobs,
        "cold": cold,
        "scheduler": scheduler,
        "quick": quick,
        "wall_s": wall,
        "longest_task_s": float(res.timings.seconds.max()) if len(res.timings) else 0.0,
        "task_s": float(stages.sum()),
        "stages_s": {str(k): float(v) for k, v in stages.items()},
        "peak_memory_mb": mem.peak / 2**20 if mem.peak else None,
        "skipped": res.skipped,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--cold", action="store_true", help="start from an empty model cache")
    parser.add_argument("--datasets", nargs="+", default=None)
    parser.add_argument("--quick", action="store_true", help="evaluate --quick")
    parser.add_argument("--no-planning", action="store_true", help="evaluate --no-planning")
    parser.add_argument(
        "--write-costs",
        action="store_true",
        help="merge the run's stage costs into nnrls/evaluation/reference_costs.csv",
    )
    parser.add_argument(
        "--workers", type=int, nargs="+", default=None, help="scaling: runs on 1, 2, ... workers"
    )
    parser.add_argument(
        "--scheduler", default="local", help="with --workers: 'local' or a scheduler address"
    )
    parser.add_argument("--out", default="benchmarks/results/bench_evaluate.json")
    args = parser.parse_args(argv)
    datasets = args.datasets or [*list_datasets(), *BODY_DATASETS]
    if args.workers:
        return scaling(datasets, args.workers, args.cold, args.scheduler, args.quick, args.out)
    r = run(
        datasets,
        args.jobs,
        args.cold,
        quick=args.quick,
        write_costs=args.write_costs,
        planning=not args.no_planning,
    )
    cache = "cold (empty model cache)" if args.cold else "warm model cache"
    print(f"nnrls evaluate, --jobs {args.jobs}, {cache}: {r['wall_s']:.1f} s wall")
    if r["peak_memory_mb"] is not None:
        print(f"peak memory, process and workers: {r['peak_memory_mb']:.0f} MB")
    print(f"{'stage':<24} {'task s':>8}")
    for stage, sec in r["stages_s"].items():
        print(f"{stage:<24} {sec:>8.1f}")
    print(f"{'all tasks':<24} {r['task_s']:>8.1f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), **r}, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def scaling(
    datasets: list[str], workers: list[int], cold: bool, scheduler: str, quick: bool, out: str
) -> int:
    """The scaling table: one run per number of workers (each cold if `cold`)."""
    rows = []
    for w in workers:
        if scheduler != "local":
            print(f"{scheduler}: start {w} worker(s) there, then press Enter", flush=True)
            input()
        rows.append(run(datasets, w, cold, scheduler=scheduler, quick=quick))
    base = rows[0]["wall_s"] * workers[0]
    print(f"{'workers':>7} {'wall s':>8} {'task s':>8} {'longest':>8} {'speed-up':>9} {'eff.':>6}")
    for w, r in zip(workers, rows, strict=True):
        eff = r["task_s"] / (w * r["wall_s"]) if r["wall_s"] else float("nan")
        print(
            f"{w:>7} {r['wall_s']:>8.1f} {r['task_s']:>8.1f} {r['longest_task_s']:>8.1f} "
            f"{base / r['wall_s']:>9.2f} {eff:>6.2f}"
        )
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"machine": platform.platform(), "scaling": rows}, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
