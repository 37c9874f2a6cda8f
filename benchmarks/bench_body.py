"""Whole-body predictors per frame and offline: siMLPe, simlpe-rls, the body RLS-PAA
network and the body Kalman filter, on 22 and 31 joints (not a test).

Run ``python benchmarks/bench_body.py [--rounds 5] [--frames 300] [--out FILE]``. For
J = 22 (30 fps, lead times 3, 8, 15, 30 frames: 100-1000 ms) and J = 31 (120 Hz, lead
times 12, 30, 60, 120 frames) on synthetic bodies, with one BLAS thread:

* parameters (offline; and adapted online);
* offline training time: siMLPe with the evaluation's configuration
  (:data:`~nnrls.evaluation.body_simlpe.SIMLPE_CONFIG`), the body network with the
  evaluation's candidate configuration (at most the evaluation's number of windows);
* per frame (median over rounds of the median over frames, wall time): the features of
  every joint, the filter step and the forecast of every joint at every lead time with
  its covariance, and the whole frame of :meth:`run_trial` (``frame``);
* ``simlpe-rls+cal``: ``simlpe-rls`` as the evaluation runs it, inside the online
  calibration (:class:`~nnrls.predictors.body_conformal.BodyConformalPredictor`, step
  0.02, a first phase of 30 frames), and both ``simlpe-rls`` rows again with the numpy
  backend (``/numpy``; the others use the evaluation's backend, compiled when numba is
  installed).

Prints a table and writes JSON. The machine may be shared: the table says what it ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from nnrls.data.body import BodySet, BodyTrial
from nnrls.evaluation.body import BODY_CANDIDATE, MAX_WINDOWS, gain_unit
from nnrls.evaluation.body_simlpe import SIMLPE_CONFIG, simlpe_rls
from nnrls.evaluation.methods import BACKEND
from nnrls.evaluation.selection import Adaptation, candidate_config
from nnrls.predictors.body import BodyKalmanCV, BodyRLSPredictor, body_windows
from nnrls.predictors.body_conformal import BodyConformalPredictor
from nnrls.predictors.simlpe import SiMLPePredictor, windows
from nnrls.training import train
from nnrls.training_simlpe import train_simlpe

CASES = {22: ((3, 8, 15, 30), 10), 31: ((12, 30, 60, 120), 20)}


def bodies(J: int, n: int, T: int, seed: int) -> BodySet:
    g = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / 30.0
    out = []
    for i in range(n):
        P = 0.2 * np.sin(2.0 * t + g.uniform(0, 6, size=(1, J, 3))) + 0.003 * g.normal(
            size=(T, J, 3)
        )
        out.append(BodyTrial(P, 1, f"t{i}", tuple(f"j{k}" for k in range(J))))
    return BodySet(out, "bench-body")


def timed(fn: Callable[[], Any], n: int) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def frame_parts(pred: Any, P: np.ndarray, kind: str) -> dict[str, Callable[[], Any]]:
    """Callables of one frame's parts, on a predictor that has run a trial."""
    k = P.shape[0] - pred.horizon - 1
    seen = np.isfinite(P).all(axis=2)
    base = getattr(pred, "base", pred)
    if hasattr(base, "_pending"):  # the last row's features again (the trial's last frame
        base._observe(k, P, seen)  # adapted on them); its earlier row was adapted on already
    if kind == "simlpe":
        return {"features": lambda: pred._features(k, P), "forecast": lambda: pred._forecast(k, P)}
    if kind.startswith("simlpe-rls+cal"):
        return {"forecast": lambda: pred._forecast(k, P)}  # features, step: the base's rows
    if kind.startswith("simlpe-rls"):
        phi, _, _ = pred._features(k, P)
        z = np.zeros((phi.shape[0], pred.n_leads))
        return {
            "features": lambda: pred._features(k, P),
            "step": lambda: pred.bank.step(z, phi),
            "forecast": lambda: pred._forecast(k, P),
        }
    if kind == "rls-paa-cv":
        s = pred._window(k, P)
        fm = pred.feature_map
        phi = fm.phi(s)
        z = np.zeros((phi.shape[0], 3 * pred.n_leads))
        return {
            "features": lambda: (fm.phi(s), fm.offset(s)),
            "step": lambda: pred.bank.step(z, phi),
            "forecast": lambda: pred._forecast(k, P),
        }
    return {"step": lambda: pred._observe(k, P, seen), "forecast": lambda: pred._forecast(k, P)}


def run_case(J: int, rounds: int, frames: int, body_epochs: int | None) -> list[dict[str, Any]]:
    leads, N = CASES[J]
    train_set = bodies(J, 6, 400, seed=J)
    test = bodies(J, 1, frames + N + leads[-1], seed=J + 1)[0].positions
    rows: list[dict[str, Any]] = []
    # offline
    Pw, Yw = windows(train_set, N, leads)
    t0 = time.perf_counter()
    w = train_simlpe(Pw, Yw, leads, SIMLPE_CONFIG)
    t_sim = time.perf_counter() - t0
    S, X = body_windows(train_set, 3, leads)
    S, X = S[:MAX_WINDOWS], X[:MAX_WINDOWS]
    t0 = time.perf_counter()
    net = train(
        S, X, candidate_config(BODY_CANDIDATE, 0, body_epochs, 3, leads), threads=1
    ).feature_map
    t_net = time.perf_counter() - t0
    a = Adaptation(1.0, 0.998, "trial")
    rls = simlpe_rls(w, a, train_set)
    preds: dict[str, Any] = {
        "simlpe": SiMLPePredictor(w).fit(train_set),
        "simlpe-rls": rls,
        "simlpe-rls+cal": BodyConformalPredictor(rls, gamma=0.02, early=30),
        "rls-paa-cv": BodyRLSPredictor(net, F0=gain_unit(net, train_set)).fit(train_set),
        "kalman-cv": BodyKalmanCV(horizon=leads),
    }
    if BACKEND != "numpy":  # the same rows in numpy too
        rls_np = simlpe_rls(w, a, train_set, backend="numpy")
        preds["simlpe-rls/numpy"] = rls_np
        preds["simlpe-rls+cal/numpy"] = BodyConformalPredictor(rls_np, gamma=0.02, early=30)
    L = len(leads)
    params = {
        "simlpe": (w.n_parameters, 0, t_sim),
        "simlpe-rls": (w.n_parameters, 3 * J * L * (N + 1), t_sim),
        "rls-paa-cv": (
            sum(W.size + b.size for W, b in [*net.hidden, net.last]),
            J * 3 * L * net.n_features,
            t_net,
        ),
        "kalman-cv": (2, 0, 0.0),
    }
    for name in list(preds):
        if name.startswith("simlpe-rls") and name not in params:
            params[name] = params["simlpe-rls"]
    for name, pred in preds.items():
        times: dict[str, list[float]] = {}
        for _ in range(rounds):
            res = pred.run_trial(test)
            times.setdefault("frame", []).append(float(np.median(res.step_seconds)))
            for part, fn in frame_parts(pred, test, name).items():
                times.setdefault(part, []).append(timed(fn, 200))
        off, online, sec = params[name]
        rows.append({
            "method": name, "joints": J, "backend": "numpy" if "numpy" in name else BACKEND,
            "leads": list(leads), "n_past": pred.n_past,
            "parameters": off, "adapted": online, "train_s": sec,
            **{f"{p}_ms": 1e3 * float(np.median(v)) for p, v in times.items()},
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--out", default="benchmarks/results/bench_body.json")
    parser.add_argument(
        "--body-epochs",
        type=int,
        default=None,
        help="the body network's epochs (default: "
        "the evaluation's); its train_s is for these epochs",
    )
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    with threadpool_limits(1):
        for J in CASES:
            rows += run_case(J, args.rounds, args.frames, args.body_epochs)
    cols = ["parameters", "adapted", "train_s", "features_ms", "step_ms", "forecast_ms",
            "frame_ms"]  # fmt: skip
    print(f"{'method':<20} {'J':>3} " + " ".join(f"{c:>12}" for c in cols))
    for r in rows:
        vals = " ".join(
            f"{r[c]:>12.3f}" if isinstance(r.get(c), float) else f"{r.get(c, '-'):>12}"
            for c in cols
        )
        print(f"{r['method']:<20} {r['joints']:>3} {vals}")
    load = os.getloadavg()
    print(f"machine: {platform.platform()}, {os.cpu_count()} cores, load {load[0]:.1f} (shared)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.platform(), "cores": os.cpu_count(), "load": list(load)}
    meta |= {"rounds": args.rounds, "body_epochs": args.body_epochs}
    out.write_text(json.dumps({**meta, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
