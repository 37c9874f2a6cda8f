"""Training time of the paper's network on the authors' Kinect training windows.

Run ``NNRLS_DATA=../shared/data python benchmarks/bench_training.py [--epochs N]``.
Prints the wall time, the final training loss and the no-adaptation MSEE (cm^2) on the
Kinect test windows for our network and for the authors' pretrained weights, and writes
the numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

from nnrls.data import load_authors_windows
from nnrls.features import MLPFeatureMap
from nnrls.training import TrainConfig, train


def msee_cm2(pred: np.ndarray, target: np.ndarray) -> float:
    return float(np.mean((100.0 * (pred - target)) ** 2))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/bench_training.json"))
    args = parser.parse_args(argv)
    w = load_authors_windows("kinect")
    if w.test_S is None or w.test_X is None:
        raise SystemExit("the Kinect file has no test windows")
    try:
        model = train(w.train_S, w.train_X, TrainConfig(epochs=args.epochs, seed=args.seed))
    except KeyboardInterrupt:
        print("interrupted; no results written")
        return 130
    ours = msee_cm2(model.feature_map.forward(w.test_S), w.test_X)
    authors = msee_cm2(MLPFeatureMap.from_authors("kinect").forward(w.test_S), w.test_X)
    rows = {
        "rows": int(w.train_S.shape[0]),
        "epochs": args.epochs,
        "train_seconds": model.train_seconds,
        "seconds_per_epoch": model.train_seconds / args.epochs,
        "final_train_loss_m2": model.loss_history[-1],
        "test_msee_cm2_ours": ours,
        "test_msee_cm2_authors": authors,
    }
    print(f"{'quantity':<28}{'value':>14}")
    for k, v in rows.items():
        print(f"{k:<28}{v:>14.6g}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"benchmark": "bench_training", "python": platform.python_version(), **rows}
    args.out.write_text(json.dumps(payload, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
