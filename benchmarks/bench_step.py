"""One RLS-PAA step at the paper's size, every way we have, against its floor.

Run ``python benchmarks/bench_step.py [--rounds 15] [--steps 400] [--out FILE]``. The
package's variants (:mod:`nnrls.bench`, also ``nnrls benchmark``) run beside the
references the speed goals are measured against, which live here, outside the package:

* ``hand-written numpy (... maths)``: the fewest numpy calls for a preset's maths (the
  RLS gain, theta, the factor N, E with the drift window; information form with a
  Cholesky solve for the default), no validation, no health check; checked equal to ours;
* ``compiled ..., kernel call``: the compiled kernel called directly on a fixed state
  (no Python around it);
* ``31 joints a frame, ...``: the per-frame work of the ``cmu-body`` whole-body
  predictor (:class:`~nnrls.predictors.body.BodyRLSPredictor`) at the paper's size (3
  past frames, 11 inputs, a 40-40 network, 41 features, 9 outputs), through the public
  API: the features of all 31 joints by one batched forward pass, the bank's step (with
  the mask the predictor passes) and the forecasts with their covariances; defaults.

Prints the table and the goals, and writes JSON.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.linalg.lapack import dposv

from nnrls.bench import (
    F0,
    LAM1,
    M_OUT,
    N_FEAT,
    VAR_W,
    WINDOW,
    Stepper,
    format_table,
    make_inputs,
    run_step_benchmark,
    write_json,
)
from nnrls.features import MLPFeatureMap
from nnrls.filters import RLSPAABank, RLSPAAConfig, RLSPAAFilter
from nnrls.filters import rls_paa_kernel as kernel

GOALS = {
    "compiled default": 6.0,
    "compiled default, msee off": 2.5,
    "31 joints a frame, numpy default": 600.0,
    "31 joints a frame, compiled default": 200.0,
}
JOINTS, N_IN = 31, 11


class HandWritten:
    r"""A preset's step in the fewest numpy calls (no validation, no checks).

    ``information=False``: the paper's plain forgetting; True: the default stabilised
    forgetting, :math:`R = F^{-1}` with one Cholesky solve. The MSEE is
    :math:`X = W \otimes N + E E^T` with the drift window of the last ``WINDOW`` changes.
    """

    def __init__(self, information: bool) -> None:
        self.information = information
        self.theta = np.zeros((M_OUT, N_FEAT))
        self.G = (np.eye(N_FEAT) / F0) if information else F0 * np.eye(N_FEAT)
        self.R0 = np.eye(N_FEAT) / F0
        self.N = np.zeros((N_FEAT, N_FEAT))
        self.E = np.zeros((M_OUT, N_FEAT))
        self.W = VAR_W * np.eye(M_OUT)
        self.innov = np.zeros((WINDOW, M_OUT))
        self.gain = np.zeros((WINDOW, N_FEAT))
        self.count = self.pos = 0
        self.S = self.W

    def step(self, z: np.ndarray, phi: np.ndarray) -> None:
        if self.information:
            R = LAM1 * self.G + (1.0 - LAM1) * self.R0 + np.outer(phi, phi)
            K = dposv(R, phi)[1]
            self.G = R
        else:
            F = self.G / LAM1
            Fphi = F @ phi
            denom = 1.0 + phi @ Fphi
            K = Fphi / denom
            self.G = F - np.outer(Fphi, Fphi) / denom
        innov = z - self.theta @ phi
        Nphi = self.N @ phi
        qN = phi @ Nphi
        e = self.E @ phi
        self.S = qN * self.W + np.outer(e, e) + self.W
        self.theta = self.theta + np.outer(innov, K)
        KN = np.outer(K, Nphi)
        self.N = self.N - (KN + KN.T) + (qN + 1.0) * np.outer(K, K)
        self.innov[self.pos], self.gain[self.pos] = innov, K
        self.pos = (self.pos + 1) % WINDOW
        self.count = min(self.count + 1, WINDOW)
        c = self.count
        self.E = self.E - np.outer(e, K) + self.innov[:c].T @ self.gain[:c] / c

    def stepper(self, zs: np.ndarray, phis: np.ndarray) -> Stepper:
        def step(i: int) -> None:
            self.step(zs[i], phis[i])

        return step


def hand_equals_ours(information: bool, steps: int = 500) -> float:
    """Largest relative difference of the forecast covariance, hand-written vs ours."""
    zs, phis = make_inputs(steps + 1, seed=1)
    h = HandWritten(information)
    cfg = RLSPAAConfig() if information else RLSPAAConfig.paper()
    f = RLSPAAFilter(N_FEAT, M_OUT, config=cfg.replace(var_w=VAR_W, F0=F0, lam1=LAM1))
    for i in range(steps):
        h.step(zs[i], phis[i])
        f.step(zs[i], phis[i])
    h.step(zs[steps], phis[steps])
    _, S = f.predict_measurement(phis[steps])
    return float(np.max(np.abs(h.S - S)) / np.max(np.abs(S)))


def kernel_only(zs: np.ndarray, phis: np.ndarray, config: RLSPAAConfig) -> Stepper:
    """The compiled kernel called directly on a fixed state (no Python around it)."""
    f = RLSPAAFilter(N_FEAT, M_OUT, config=config.replace(var_w=VAR_W, backend="compiled"))
    for i in range(50):
        f.step(zs[i], phis[i])
    s, c, W = f._t.state, f._c, f._W  # the benchmark looks inside
    empty = np.zeros((1, 0, 0))
    msee = s.N is not None
    N, E, ib, gb = (s.N, s.E, s.innov, s.gains) if msee else (empty,) * 4
    outs = [np.empty_like(a) for a in (s.theta, s.gain, N, E, ib, gb, s.n_changes, s.pos, s.k)]
    tail = [np.empty((1, M_OUT)), np.empty((1, M_OUT)), np.empty((1, M_OUT, M_OUT))]
    tail += [np.empty((1, N_FEAT))]  # z, innovation, S, K, then the denominator and status
    tail += [np.empty(1), np.empty(1, dtype=np.int64)]
    par = np.array([c.lam1, c.lam2, 1.0])
    flags = np.array([c.information, msee, c.drift, True], dtype=np.int64)
    ones = np.ones(1, dtype=bool)
    head = (s.theta, s.gain, N, E, ib, gb, s.n_changes, s.pos, s.k)
    Z, P = zs[:, None, :].copy(), phis[:, None, :].copy()

    def step(i: int) -> None:
        kernel.kron_step(*head, P[i], Z[i], ones, W, W, c.R0, par, flags, *outs, *tail)

    return step


def body_frame(steps: int, config: RLSPAAConfig) -> Stepper:
    """One frame of the whole-body predictor, 31 joints (features, step, forecasts)."""
    g = np.random.default_rng(2)
    hidden = [(g.normal(size=(N_IN, 40)) * 0.3, np.zeros(40))]
    hidden.append((g.normal(size=(40, N_FEAT - 1)) * 0.2, np.zeros(N_FEAT - 1)))
    net = MLPFeatureMap(hidden, (g.normal(size=(N_FEAT - 1, M_OUT)) * 0.1, np.zeros(M_OUT)))
    bank = RLSPAABank(JOINTS, N_FEAT, M_OUT, theta=net.initial_theta(),
                      config=config.replace(var_w=VAR_W))  # fmt: skip
    S = g.normal(size=(steps, JOINTS, N_IN))
    zs = g.normal(scale=0.1, size=(steps, JOINTS, M_OUT))
    seen = np.ones(JOINTS, dtype=bool)

    def step(i: int) -> None:
        phi, off = net.phi(S[i]), net.offset(S[i])  # every joint in one batched call
        bank.step(zs[i] - off, phi, seen)
        bank.predict_measurement(phi)

    return step


def references(zs: np.ndarray, phis: np.ndarray) -> dict[str, Stepper]:
    """The hand-written steps and the kernel calls."""
    out = {
        "hand-written numpy (default maths)": HandWritten(True).stepper(zs, phis),
        "hand-written numpy (paper maths)": HandWritten(False).stepper(zs, phis),
    }
    if kernel.available():
        default, paper = RLSPAAConfig(), RLSPAAConfig.paper()
        out["compiled default, kernel call"] = kernel_only(zs, phis, default)
        out["compiled default, msee off, kernel call"] = kernel_only(
            zs, phis, default.replace(msee="off")
        )
        out["compiled paper, kernel call"] = kernel_only(zs, phis, paper)
    out["31 joints a frame, numpy default"] = body_frame(len(zs), RLSPAAConfig())
    if kernel.available():
        compiled = RLSPAAConfig(backend="compiled")
        out["31 joints a frame, compiled default"] = body_frame(len(zs), compiled)
    return out


def ratios(us: dict[str, float]) -> list[str]:
    """The goals stated as ratios: ours against the references."""
    pairs = [
        ("numpy default", "hand-written numpy (default maths)", 1.0),
        ("numpy paper", "hand-written numpy (paper maths)", 1.0),
        ("compiled default", "compiled default, kernel call", 1.3),
        ("compiled default, msee off", "compiled default, msee off, kernel call", 1.3),
    ]
    return [
        f"{a} / {b}: {us[a] / us[b]:.2f} (goal <= {goal:g})"
        for a, b, goal in pairs
        if a in us and b in us
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--steps", type=int, default=400, help="steps per block")
    parser.add_argument("--out", default="benchmarks/results/bench_step.json")
    args = parser.parse_args(argv)
    us = run_step_benchmark(args.rounds, args.steps, extra=references)
    checks = [
        f"hand-written vs ours, forecast covariance after 500 steps: default maths "
        f"{hand_equals_ours(True):.1e}, paper maths {hand_equals_ours(False):.1e} relative"
    ]
    print(format_table(us, GOALS, (*ratios(us), *checks)))
    out = write_json(us, Path(args.out), args.rounds, args.steps, GOALS, ratios=ratios(us))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
