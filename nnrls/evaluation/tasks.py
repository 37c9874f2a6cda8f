"""Running the evaluation's tasks: in this process, in joblib's processes, or on Dask.

Every task pins BLAS to one thread (threadpoolctl), so that parallel tasks do not
oversubscribe the cores, and is timed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from threadpoolctl import threadpool_limits
from tqdm import tqdm

__all__ = ["SchedulerError", "call", "run_tasks"]


class SchedulerError(ValueError):
    """The dask scheduler of ``--scheduler`` cannot be reached."""


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """Run a task with BLAS pinned to one thread; return its result and wall seconds."""
    t0 = time.perf_counter()
    with threadpool_limits(1):
        out = fn(*args)
    return out, time.perf_counter() - t0


def call(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``: one task of any top-level function, so that the tasks of several
    stages run in one phase (one :func:`run_tasks` call)."""
    return fn(*args)


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
    desc: str = "tasks",
    log: Callable[..., Any] | None = None,
) -> list[tuple[Any, float]]:
    """``[(fn(*task), seconds), ...]`` in the order of `tasks`, in parallel.

    With `progress`, a progress bar; else, with `log`, one line when the stage is done.

    ``scheduler`` None runs joblib's processes (``jobs`` of them; one runs inline);
    ``"local"`` starts a Dask LocalCluster of ``jobs`` single-threaded workers, and any
    other string is the address of a running ``dask.distributed`` scheduler. The tasks'
    arguments (data, networks, fits) are shipped to the workers with the tasks.
    """
    if not tasks:
        return []
    t0 = time.perf_counter()
    if scheduler is not None:
        out = _run_dask(fn, tasks, jobs, scheduler, progress, desc)
    elif jobs == 1:
        bar = tqdm(tasks, desc=desc, unit="task", disable=not progress)
        out = [_timed(fn, *t) for t in bar]
    else:
        from joblib import Parallel, delayed

        runner = Parallel(n_jobs=jobs, return_as="generator")
        gen: Iterator[tuple[Any, float]] = runner(delayed(_timed)(fn, *t) for t in tasks)
        out = list(tqdm(gen, total=len(tasks), desc=desc, unit="task", disable=not progress))
    if log is not None and not progress:
        n = len(tasks)
        log(f"{desc}: {n} task{'' if n == 1 else 's'} in {time.perf_counter() - t0:.1f} s")
    return out


def _run_dask(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    jobs: int,
    scheduler: str,
    progress: bool,
    desc: str,
) -> list[tuple[Any, float]]:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("--scheduler needs dask.distributed: pip install 'nnrls[dask]'") from exc
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, ValueError, TypeError) as exc:  # a bad address, or nothing there
            raise SchedulerError(
                f"cannot reach the dask scheduler {scheduler!r} ({type(exc).__name__}: "
                f"{exc}); start one (`dask scheduler`) and give its address, tcp://host:8786, "
                "or use --scheduler local"
            ) from exc
    try:
        futures = [client.submit(_timed, fn, *t, pure=False) for t in tasks]
        for _ in tqdm(as_completed(futures), total=len(futures), desc=desc, disable=not progress):
            pass
        results: list[tuple[Any, float]] = client.gather(futures)
        return results
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
