"""A real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes started from
distributed's command line on localhost (random ports), and ``nnrls evaluate`` run on it
through ``--scheduler tcp://...`` gives the results of ``--jobs 1``, for one seed and for
``--seeds``."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("dask.distributed")

#: What the runs evaluate: a built-in set that needs no download, every kind of task
#: (networks, folds' candidates, the selection, fits, method runs).
ARGS = [
    "--quick",
    "--datasets",
    "ti",
    "--no-planning",
    "--no-figures",
    "--quiet",
    "--methods",
    "rls-paa",
    "rls-paa-cv",
    "nn-static",
    "kalman-cv",
    "particle-cv",
]


def _dask() -> list[str]:
    """distributed's command line (the ``dask`` script beside this Python)."""
    script = Path(sys.executable).with_name("dask")
    if script.is_file():
        return [str(script)]
    found = shutil.which("dask")
    if found is None:  # pragma: no cover - depends on the environment
        pytest.fail("the `dask` command of distributed is not installed")
    return [found]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict[str, str]]]:
    """The address of a scheduler with two single-threaded workers, and the environment
    the runs share with the workers (the data and the cache on this machine)."""
    root = tmp_path_factory.mktemp("cluster")
    env = dict(os.environ)
    env["NNRLS_CACHE"] = str(root / "cache")
    env.setdefault("MPLBACKEND", "Agg")
    info = root / "scheduler.json"
    stack = contextlib.ExitStack()
    logs = [
        stack.enter_context(open(root / f"{name}.log", "w"))  # noqa: SIM115 (closed by the stack)
        for name in ("scheduler", "worker1", "worker2")
    ]
    procs = [
        subprocess.Popen(
            [
                *_dask(),
                "scheduler",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(info),
            ],
            env=env,
            stdout=logs[0],
            stderr=subprocess.STDOUT,
            cwd=root,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not info.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        if not info.is_file():
            pytest.fail(f"dask scheduler did not start: {(root / 'scheduler.log').read_text()}")
        for i in (1, 2):
            procs.append(
                subprocess.Popen(
                    [
                        *_dask(),
                        "worker",
                        "--scheduler-file",
                        str(info),
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--local-directory",
                        str(root / f"w{i}"),
                        "--name",
                        f"worker{i}",
                    ],
                    env=env,
                    stdout=logs[i],
                    stderr=subprocess.STDOUT,
                    cwd=root,
                )
            )
        address = json.loads(info.read_text())["address"]
        from dask.distributed import Client

        with Client(address, timeout=60) as client:  # type: ignore[no-untyped-call]
            client.wait_for_workers(2, timeout=120)
            assert len(client.scheduler_info()["workers"]) == 2
        yield address, env
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:  # pragma: no cover - a hung process
                p.kill()
        stack.close()


def _evaluate(
    out: Path, env: dict[str, str], *extra: str, cache: Path | None = None
) -> pd.DataFrame:
    """``nnrls evaluate`` as a user runs it; its results.csv without the step times."""
    if cache is not None:
        env = {**env, "NNRLS_CACHE": str(cache)}
    cmd = [sys.executable, "-m", "nnrls.cli", "evaluate", *ARGS, "--out", str(out), *extra]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    res = pd.read_csv(out / "results.csv")
    return res[res.metric != "step_us"].reset_index(drop=True)


@pytest.mark.parametrize("seeds", [["--seed", "0"], ["--seeds", "0", "1"]], ids=["seed", "seeds"])
def test_a_cluster_of_scheduler_and_worker_processes_gives_the_results_of_one_job(
    cluster: tuple[str, dict[str, str]], tmp_path: Path, seeds: list[str]
) -> None:
    address, env = cluster
    assert address.startswith("tcp://")
    # the run on the cluster shares the workers' cache; the one-job run has a cache of
    # its own, so that each trains its networks and makes its selection itself
    dist = _evaluate(tmp_path / "dist", env, "--scheduler", address, *seeds)
    one = _evaluate(tmp_path / "one", env, "--jobs", "1", *seeds, cache=tmp_path / "cache1")
    assert len(one) > 100
    pd.testing.assert_frame_equal(one, dist)
    manifest = json.loads((tmp_path / "dist" / "manifest.json").read_text())
    assert manifest["scheduler"] == address
