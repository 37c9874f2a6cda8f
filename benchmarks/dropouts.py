"""What sensor dropouts cost each method on the real data sets (not a timed test).

Run ``python benchmarks/dropouts.py [--datasets tv,ti,kinect,cmu] [--share 0.1]``. For
each data set, the methods are fitted on the training trials as the evaluation fits
them; each test trial is run clean and with a share of its frames missing (NaN rows,
chosen at random with a seed per trial), and the MSEE is scored on the targets that
exist. Prints the ratio (dropouts / clean) per method and writes JSON.

An adaptive network learns only from windows and targets that were observed in full:
with 10 % of frames missing about half the N + M = 6-frame pairs are incomplete, so it
adapts on half the data. The methods that need the cross-validated selection
(``rls-paa-cv``, ``mix-cv``) are fitted by :func:`~nnrls.evaluation.fit.fit_method`, which
reuses the evaluation's cached selection when there is one.
"""

from __future__ import annotations

import argparse
import json
import platform
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nnrls.data import load_dataset, prepare
from nnrls.data.glitches import mark_glitches
from nnrls.evaluation.fit import fit_method
from nnrls.evaluation.methods import SELECTED, build_method, train_networks

METHODS = ("rls-paa", "rls-paa-cv", "mix-cv", "nn-static", "kalman-cv", "const-velocity")


def measure(
    dataset: str, methods: tuple[str, ...], share: float, trials: int
) -> list[dict[str, object]]:
    """Clean and gappy MSEE (m^2) of each method on up to `trials` test trials."""
    train, test = load_dataset(dataset)
    train, test = prepare(mark_glitches(train)), prepare(mark_glitches(test))
    nets = train_networks(dataset, train)
    rows: list[dict[str, object]] = []
    for method in tqdm(methods, desc=dataset, unit="method"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if method in SELECTED:
                pred = fit_method(train, method, name=dataset, progress=False)
            else:
                pred = build_method(method, nets, train)
        clean_sq, gap_sq, gap_n = [], 0.0, 0
        for i, tr in enumerate(list(test)[:trials]):
            P = np.asarray(tr.positions)
            clean_sq.append(pred.run_trial(P, tr.label).errors ** 2)
            Q = P.copy()
            Q[np.random.default_rng(i).random(len(P)) < share] = np.nan
            res = pred.run_trial(Q, tr.label)
            exists = np.isfinite(res.targets)
            gap_sq += float(np.sum(np.where(exists, res.errors, 0.0) ** 2))
            gap_n += int(exists.sum())
        clean = float(np.mean(np.concatenate(clean_sq)))
        gappy = gap_sq / gap_n
        rows.append(
            {
                "dataset": dataset,
                "method": method,
                "msee_clean_cm2": 1e4 * clean,
                "msee_dropouts_cm2": 1e4 * gappy,
                "ratio": gappy / clean,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", default="tv,ti,kinect,cmu")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--share", type=float, default=0.1, help="share of frames missing")
    parser.add_argument("--trials", type=int, default=30, help="test trials per data set")
    parser.add_argument("--out", default="benchmarks/results/dropouts.json")
    args = parser.parse_args(argv)
    if not 0.0 < args.share < 1.0:
        parser.error(f"--share must be in (0, 1), got {args.share}")
    rows = []
    for ds in args.datasets.split(","):
        rows += measure(ds, tuple(args.methods.split(",")), args.share, args.trials)
    print(f"{'dataset':<10} {'method':<16} {'clean cm2':>10} {'dropouts':>10} {'ratio':>6}")
    for r in rows:
        print(
            f"{r['dataset']!s:<10} {r['method']!s:<16} {r['msee_clean_cm2']:>10.4g} "
            f"{r['msee_dropouts_cm2']:>10.4g} {r['ratio']:>6.2f}"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.platform(), "share": args.share, "trials": args.trials}
    out.write_text(json.dumps({**meta, "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
