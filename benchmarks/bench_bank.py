"""The filter bank against separate filters, per frame, at the paper's size (not a test).

Run ``python benchmarks/bench_bank.py [--rounds 9] [--out FILE]``. For J in {1, 5, 15, 31}
joints (41 features, 9 outputs each), side by side in one process (median of interleaved
rounds, process CPU time, one BLAS thread):

* ``bank``: one :meth:`RLSPAABank.step` a frame, with the structured MSEE and without;
* ``separate``: J :meth:`RLSPAAFilter.step` calls a frame;
* ``frame``: with the paper's settings and with the defaults (stabilised forgetting,
  whose gain K needs one solve per joint), the whole frame of the whole-body
  predictor's arithmetic: the features of all J windows by one batched forward pass
  of a 40-40 network, the bank step and the forecasts with their covariances
  (against J per-joint feature calls, J steps and J forecasts);
* ``compiled bank``: the same frame with the bank's compiled backend (numba);
* the single filter's step without the MSEE.

Prints a table and writes JSON.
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

from nnrls.features import MLPFeatureMap
from nnrls.filters import RLSPAABank, RLSPAAConfig, RLSPAAFilter
from nnrls.filters.config import Backend

N_FEAT, M_OUT, N_IN = 41, 9, 11


def network(seed: int = 0) -> MLPFeatureMap:
    g = np.random.default_rng(seed)
    return MLPFeatureMap(
        [(g.normal(size=(N_IN, 40)) * 0.3, np.zeros(40)), (g.normal(size=(40, 40)) * 0.2,
                                                           np.zeros(40))],
        (g.normal(size=(40, M_OUT)) * 0.1, np.zeros(M_OUT)),
    )  # fmt: skip


def variants(J: int, steps: int) -> dict[str, Callable[[int], None]]:
    g = np.random.default_rng(J)
    S = g.normal(size=(steps, J, N_IN))
    phis = np.abs(g.normal(size=(steps, J, N_FEAT)))
    phis[..., -1] = 1.0
    zs = g.normal(size=(steps, J, M_OUT)) * 0.1
    net = network()
    out: dict[str, Callable[[int], None]] = {}
    for label, msee in (("msee", "structured"), ("no msee", "off")):
        cfg = RLSPAAConfig.paper(var_w=1e-4, msee=msee)
        bank = RLSPAABank(J, N_FEAT, M_OUT, config=cfg)
        singles = [RLSPAAFilter(N_FEAT, M_OUT, config=cfg) for _ in range(J)]

        def bank_step(i: int, bank: RLSPAABank = bank) -> None:
            bank.step(zs[i], phis[i])

        def separate(i: int, singles: list[RLSPAAFilter] = singles) -> None:
            for j, f in enumerate(singles):
                f.step(zs[i, j], phis[i, j])

        out[f"bank, {label}"] = bank_step
        out[f"separate, {label}"] = separate
    try:
        import numba  # noqa: F401

        backends: tuple[Backend, ...] = ("numpy", "compiled")
    except ImportError:  # pragma: no cover - depends on the environment
        backends = ("numpy",)
    for backend in backends[1:]:
        for preset, cfg in (("paper", RLSPAAConfig.paper(var_w=1e-4, backend=backend)),
                            ("default", RLSPAAConfig(var_w=1e-4, backend=backend))):  # fmt: skip
            cbank = RLSPAABank(J, N_FEAT, M_OUT, config=cfg)

            def frame_compiled(i: int, cbank: RLSPAABank = cbank) -> None:
                phi = net.phi(S[i])
                cbank.step(zs[i], phi)
                cbank.predict_measurement(phi)

            out[f"frame ({preset}: features, step, forecast), compiled bank"] = frame_compiled
    for preset, cfg in (("paper", RLSPAAConfig.paper(var_w=1e-4)),
                        ("default", RLSPAAConfig(var_w=1e-4))):  # fmt: skip
        fbank = RLSPAABank(J, N_FEAT, M_OUT, config=cfg)
        fsingles = [RLSPAAFilter(N_FEAT, M_OUT, config=cfg) for _ in range(J)]

        def frame_bank(i: int, fbank: RLSPAABank = fbank) -> None:
            phi = net.phi(S[i])  # one batched forward pass for all joints
            fbank.step(zs[i], phi)
            fbank.predict_measurement(phi)

        def frame_separate(i: int, fsingles: list[RLSPAAFilter] = fsingles) -> None:
            for j, f in enumerate(fsingles):
                phi = net.phi(S[i, j])
                f.step(zs[i, j], phi)
                f.predict_measurement(phi)

        out[f"frame ({preset}: features, step, forecast), bank"] = frame_bank
        out[f"frame ({preset}: features, step, forecast), separate"] = frame_separate
    return out


def bench(rounds: int, steps: int) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    with threadpool_limits(1):
        for J in (1, 5, 15, 31):
            vs = variants(J, rounds * steps + 5)
            times: dict[str, list[float]] = {k: [] for k in vs}
            for fn in vs.values():
                for i in range(3):
                    fn(i)
            for r in range(rounds):
                for name, fn in vs.items():
                    t0 = time.process_time()
                    for i in range(5 + r * steps, 5 + (r + 1) * steps):
                        fn(i)
                    times[name].append((time.process_time() - t0) / steps * 1e6)
            for name, v in times.items():
                rows.append({"joints": J, "variant": name, "us_per_frame": float(np.median(v))})
        f = RLSPAAFilter(N_FEAT, M_OUT, config=RLSPAAConfig.paper(var_w=1e-4, msee="off"))
        g = np.random.default_rng(0)
        phis = np.abs(g.normal(size=(2000, N_FEAT)))
        zs = g.normal(size=(2000, M_OUT))
        t0 = time.process_time()
        for i in range(2000):
            f.step(zs[i], phis[i])
        rows.append({"joints": 1, "variant": "single RLSPAAFilter, no msee",
                     "us_per_frame": (time.process_time() - t0) / 2000 * 1e6})  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--steps", type=int, default=40, help="frames per block")
    parser.add_argument("--out", default="benchmarks/results/bench_bank.json")
    args = parser.parse_args(argv)
    rows = bench(args.rounds, args.steps)
    print(f"{'joints':>6}  {'variant':<52} {'us / frame':>11}")
    for r in rows:
        print(f"{r['joints']:>6}  {r['variant']!s:<52} {r['us_per_frame']:>11.1f}")
    d = {str(r["variant"]): float(r["us_per_frame"]) for r in rows if r["joints"] == 31}  # type: ignore[arg-type]
    for preset in ("paper", "default"):
        a = d[f"frame ({preset}: features, step, forecast), bank"]
        b = d[f"frame ({preset}: features, step, forecast), separate"]
        print(
            f"31 joints, a whole frame, {preset} settings: bank {a:.0f} us against "
            f"separate {b:.0f} us ({b / a:.1f} times faster; goal <= 600 us, >= 3 times)"
        )
        c = d.get(f"frame ({preset}: features, step, forecast), compiled bank")
        if c is not None:
            print(f"  the same with the compiled bank: {c:.0f} us (goal <= 200 us)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
