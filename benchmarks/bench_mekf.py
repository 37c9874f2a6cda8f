"""MEKF per step at the paper's size, beside RLS-PAA and online SGD / Adam (not a test).

Run ``python benchmarks/bench_mekf.py [--steps 300] [--out FILE]``. The network is the
paper's (11 inputs, two hidden layers of 40 ReLU units, 9 outputs); each variant steps
the same random inputs and measurements (process CPU time per step, median of
interleaved blocks, one BLAS thread). Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from nnrls.filters import RLSPAAConfig, RLSPAAFilter
from nnrls.filters.mekf import MEKFFilter, jacobian


def network(seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    g = np.random.default_rng(seed)
    return [
        (g.normal(size=(11, 40)) * 0.3, g.normal(size=40) * 0.1),
        (g.normal(size=(40, 40)) * 0.2, g.normal(size=40) * 0.1),
        (g.normal(size=(40, 9)) * 0.1, np.zeros(9)),
    ]


def variants(steps: int) -> dict[str, Callable[[int], None]]:
    g = np.random.default_rng(1)
    hs = g.normal(size=(steps, 11))
    zs = g.normal(size=(steps, 9)) * 0.1
    layers = network()
    out: dict[str, Callable[[int], None]] = {}
    for adapt, label in ((1, "last layer"), (2, "last two layers"), ("all", "all layers")):
        for blocks in ("neuron", "tensor"):
            if blocks == "tensor" and adapt != 1:
                continue  # the 1,600 x 1,600 block of a hidden layer: see the docs
            for aw in ("regularized", None):
                f = MEKFFilter(layers, adapt=adapt, blocks=blocks, P0=1e-2, R=1e-3,
                               anti_windup=aw)  # fmt: skip

                def step(i: int, f: MEKFFilter = f) -> None:
                    f.step(zs[i], hs[i])
                    f.predict_measurement(hs[i])

                name = f"MEKF {label}, {blocks} blocks, " + (
                    "stabilised" if aw else "plain forgetting"
                )
                out[name] = step
    probe = MEKFFilter(layers, adapt=1)
    phis = np.array([np.append(jacobian(probe.consts, probe.x, h)[1][0, :40], 1.0) for h in hs])
    for preset, cfg in (("default", RLSPAAConfig(var_w=1e-3)),
                        ("paper", RLSPAAConfig.paper(var_w=1e-3))):  # fmt: skip
        r = RLSPAAFilter(41, 9, config=cfg)

        def rls(i: int, r: RLSPAAFilter = r) -> None:
            r.step(zs[i], phis[i])
            r.predict_measurement(phis[i])

        out[f"RLS-PAA ({preset}), last layer"] = rls
    grad = MEKFFilter(layers, adapt=2)
    x = [grad.x.copy()]
    Rinv = np.eye(9) * 1e3

    def sgd(i: int) -> None:
        y, H = jacobian(grad.consts, x[0], hs[i])  # forward and back-propagation
        x[0] = x[0] + 1e-6 * (H.T @ (Rinv @ (zs[i] - y)))  # one gradient step
        jacobian(grad.consts, x[0], hs[i])  # the forecast

    out["online SGD, last two layers (gradient step and forecast)"] = sgd
    return out


def bench(steps: int, rounds: int) -> list[dict[str, object]]:
    vs = variants(steps * rounds + 5)
    times: dict[str, list[float]] = {k: [] for k in vs}
    with threadpool_limits(1):
        for fn in vs.values():
            for i in range(3):
                fn(i)
        for r in range(rounds):
            for name, fn in vs.items():
                t0 = time.process_time()
                for i in range(5 + r * steps, 5 + (r + 1) * steps):
                    fn(i)
                times[name].append((time.process_time() - t0) / steps * 1e6)
    return [{"variant": k, "us_per_step": float(np.median(v))} for k, v in times.items()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="steps per block")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default="benchmarks/results/bench_mekf.json")
    args = parser.parse_args(argv)
    rows = bench(args.steps, args.rounds)
    print(f"{'variant':<78} {'us / step':>10}")
    for r in rows:
        print(f"{r['variant']!s:<78} {r['us_per_step']:>10.1f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
