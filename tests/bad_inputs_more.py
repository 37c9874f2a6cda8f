# mypy: disable-error-code="misc,arg-type"
"""Bad and edge inputs of the whole-body and MEKF wing (in the sweep of tests/bad_inputs.py):
:class:`~nnrls.filters.RLSPAABank`, :class:`~nnrls.filters.MEKFFilter`, the whole-body
predictors, :class:`~nnrls.predictors.MEKFPredictor` and
:class:`~nnrls.predictors.OnlineGradientPredictor`."""

from __future__ import annotations

from typing import Any

import numpy as np

from nnrls.filters import MEKFFilter, RLSPAABank
from nnrls.predictors import MEKFPredictor, OnlineGradientPredictor
from nnrls.predictors.body import BodyConstantVelocity, BodyKalmanCV, BodyRLSPredictor


def _bank() -> RLSPAABank:
    b = RLSPAABank(3, 4, 2, var_w=0.05)
    g = np.random.default_rng(2)
    for _ in range(4):
        b.step(g.normal(size=(3, 2)), np.abs(g.normal(size=(3, 4))))
    return b


def _layers() -> list[tuple[np.ndarray, np.ndarray]]:
    g = np.random.default_rng(3)
    return [(g.normal(size=(4, 5)), np.zeros(5)), (g.normal(size=(5, 2)), np.zeros(2))]


def _mekf() -> MEKFFilter:
    f = MEKFFilter(_layers(), adapt=2, R=0.1)
    g = np.random.default_rng(4)
    for _ in range(3):
        f.step(g.normal(size=2), g.normal(size=4))
    return f


def cases(check: Any, net: Any, train: Any) -> list[Any]:
    """The cases; `check` is ``bad_inputs.check``, `net` a small network, `train` trials."""
    out = []
    ok_z, ok_phi = np.zeros((3, 2)), np.ones((3, 4))
    bank_bad = {
        "z of the wrong shape": (lambda b: b.step(np.zeros((3, 3)), ok_phi), ("z",)),
        "phi of the wrong shape": (lambda b: b.step(ok_z, np.ones((2, 4))), ("phi",)),
        "phi with NaN, no mask": (lambda b: b.step(ok_z, np.full((3, 4), np.nan)), ("phi",)),
        "z with NaN, no mask": (lambda b: b.step(np.full((3, 2), np.nan), ok_phi), ("z",)),
        "z with inf": (lambda b: b.step(np.full((3, 2), np.inf), ok_phi), ("z",)),
        "complex phi": (lambda b: b.step(ok_z, ok_phi * 1j), ("phi",)),
        "string z": (lambda b: b.step("zeros", ok_phi), ("z",)),
        "None phi": (lambda b: b.step(ok_z, None), ("phi",)),
        "mask of ints": (lambda b: b.step(ok_z, ok_phi, mask=np.ones(3, int)), ("mask",)),
        "mask of the wrong length": (
            lambda b: b.step(ok_z, ok_phi, mask=np.ones(2, bool)),
            ("mask",),
        ),
        "a huge finite z (1e200)": (  # refused before the step, as the single filter does
            lambda b: b.step(np.full((3, 2), 1e200), ok_phi),
            ("z", "magnitude"),
        ),
        "a huge finite phi (1e200)": (
            lambda b: b.step(ok_z, np.full((3, 4), 1e200)),
            ("phi", "magnitude"),
        ),
        "forecast phi of the wrong shape": (
            lambda b: b.predict_measurement(np.ones((3, 5))),
            ("phi",),
        ),
        "forecast phi with NaN": (
            lambda b: b.predict_measurement(np.full((3, 4), np.nan)),
            ("phi",),
        ),
    }
    for case, (call, names) in bank_bad.items():
        out.append(check("bank", case, call, names, _bank))
    out.append(check("bank", "a masked joint with NaN rows", lambda b: b.step(
        np.where(np.array([True, False, True])[:, None], np.nan, np.zeros((3, 2))), ok_phi,
        mask=np.array([False, True, False])), (), _bank, handled=True))  # fmt: skip
    ctor_bad = {
        "F0 negative": (lambda _: RLSPAABank(2, 3, 2, F0=-1.0), ("F0",)),
        "F0 zero": (lambda _: RLSPAABank(2, 3, 2, F0=0.0), ("F0",)),
        "var_w negative": (lambda _: RLSPAABank(2, 3, 2, var_w=-1.0), ("var_w",)),
        "var_w not symmetric": (
            lambda _: RLSPAABank(2, 3, 2, var_w=[[1.0, 0.5], [0.0, 1.0]]),
            ("var_w",),
        ),
        "n_filters zero": (lambda _: RLSPAABank(0, 3, 2), ("n_filters",)),
        "theta of the wrong shape": (
            lambda _: RLSPAABank(2, 3, 2, theta=np.zeros((3, 3))),
            ("theta",),
        ),
        "dense MSEE": (lambda _: RLSPAABank(2, 3, 2, msee="dense"), ("msee",)),
    }
    for case, (call, names) in ctor_bad.items():
        out.append(check("bank", case, call, names))
    h, z = np.zeros(4), np.zeros(2)
    mekf_bad = {
        "z of the wrong shape": (lambda f: f.step(np.zeros(3), h), ("z",)),
        "h of the wrong shape": (lambda f: f.step(z, np.zeros(5)), ("h",)),
        "h with NaN": (lambda f: f.step(z, np.full(4, np.nan)), ("h",)),
        "z with inf": (lambda f: f.step(np.full(2, np.inf), h), ("z",)),
        "complex h": (lambda f: f.step(z, h * 1j), ("h",)),
        "string z": (lambda f: f.step("z", h), ("z",)),
        "forecast h with NaN": (lambda f: f.predict_measurement(np.full(4, np.nan)), ("h",)),
        "a huge finite z (1e200)": (lambda f: f.step(np.full(2, 1e200), h), ("z",)),
        "a forecast that overflows": (
            lambda f: f.predict_measurement(np.full(4, 1e200)),
            ("h",),
        ),
        "batch zs with inf": (
            lambda f: f.batch_filter(np.full((2, 2), np.inf), np.zeros((2, 4))),
            ("zs",),
        ),
        "batch hs of the wrong shape": (
            lambda f: f.batch_filter(np.zeros((2, 2)), np.zeros((2, 3))),
            ("hs",),
        ),
    }
    for case, (call, names) in mekf_bad.items():
        out.append(check("mekf", case, call, names, _mekf))
    out.append(check("mekf", "z None (no measurement)", lambda f: (f.step(None, h), f.x)[1], (),
                     _mekf, handled=True))  # fmt: skip
    mctor = {
        "adapt too many layers": (lambda _: MEKFFilter(_layers(), adapt=3), ("adapt",)),
        "adapt zero": (lambda _: MEKFFilter(_layers(), adapt=0), ("adapt",)),
        "unknown blocks": (lambda _: MEKFFilter(_layers(), blocks="rows"), ("blocks",)),
        "lam zero": (lambda _: MEKFFilter(_layers(), lam=0.0), ("lam",)),
        "lam above one": (lambda _: MEKFFilter(_layers(), lam=1.5), ("lam",)),
        "P0 negative": (lambda _: MEKFFilter(_layers(), P0=-1.0), ("P0",)),
        "R not positive definite": (lambda _: MEKFFilter(_layers(), R=0.0), ("R",)),
        "Q negative": (lambda _: MEKFFilter(_layers(), Q=-1.0), ("Q",)),
        "mu_v one": (lambda _: MEKFFilter(_layers(), mu_v=1.0), ("mu_v",)),
        "k_p zero": (lambda _: MEKFFilter(_layers(), k_p=0), ("k_p",)),
        "multi_epoch reversed": (
            lambda _: MEKFFilter(_layers(), multi_epoch=(2.0, 1.0)),
            ("multi_epoch",),
        ),
        "multi_epoch of three": (
            lambda _: MEKFFilter(_layers(), multi_epoch=(1.0, 2.0, 3.0)),
            ("multi_epoch",),
        ),
        "unknown anti_windup": (
            lambda _: MEKFFilter(_layers(), anti_windup="trace"),
            ("anti_windup",),
        ),
        "layers that do not chain": (
            lambda _: MEKFFilter(
                [(np.zeros((3, 2)), np.zeros(2)), (np.zeros((4, 1)), np.zeros(1))]
            ),
            ("layers",),
        ),
        "a NaN bias": (
            lambda _: MEKFFilter([(np.zeros((3, 2)), np.full(2, np.nan))]),
            ("layers",),
        ),
    }
    for case, (call, names) in mctor.items():
        out.append(check("mekf", case, call, names))
    P = np.cumsum(np.full((30, 2, 3), 0.01), axis=0)
    body_bad = {
        "positions of two axes": (lambda p: p.run_trial(np.zeros((30, 2, 2))), ("positions",)),
        "positions with inf": (lambda p: p.run_trial(np.full((30, 2, 3), np.inf)), ("positions",)),
        "complex positions": (lambda p: p.run_trial(P * 1j), ("positions",)),
        "string positions": (lambda p: p.run_trial("walk"), ("positions",)),
    }
    for case, (call, names) in body_bad.items():
        out.append(check("body", case, call, names,
                         lambda: BodyConstantVelocity(cov=np.eye(9) * 1e-4)))  # fmt: skip
    out.append(check("body", "a joint missing for a few frames", lambda p: p.run_trial(
        np.where(np.arange(30)[:, None, None] == 10, np.nan, P)).means[:5], (),
        lambda: BodyKalmanCV(), handled=True))  # fmt: skip
    bctor = {
        "kalman q negative": (lambda _: BodyKalmanCV(q=-1.0), ("q",)),
        "kalman r zero": (lambda _: BodyKalmanCV(r=0.0), ("r",)),
        "rls scales negative": (lambda _: BodyRLSPredictor(net, scales=[1, -1, 1]), ("scales",)),
        "rls reset unknown": (lambda _: BodyRLSPredictor(net, reset="never"), ("reset",)),
        "rls before fit": (lambda _: BodyRLSPredictor(net).run_trial(P), ("var_w",)),
    }
    for case, (call, names) in bctor.items():
        out.append(check("body", case, call, names))
    octor = {
        "mekf gain negative": (lambda _: MEKFPredictor(net, gain=-1.0), ("gain",)),
        "mekf reset unknown": (lambda _: MEKFPredictor(net, reset="never"), ("reset",)),
        "mekf before fit": (lambda _: MEKFPredictor(net).run_trial(P[:, 0], 1), ("fit",)),
        "sgd unknown optimizer": (
            lambda _: OnlineGradientPredictor(net, "rmsprop"),
            ("optimizer",),
        ),
        "sgd lr zero": (lambda _: OnlineGradientPredictor(net, lr=0.0), ("lr",)),
        "adam one beta": (
            lambda _: OnlineGradientPredictor(net, "adam", betas=(0.9,)),
            ("betas",),
        ),
        "adam beta one": (
            lambda _: OnlineGradientPredictor(net, "adam", betas=(0.9, 1.0)),
            ("betas",),
        ),
        "diverge_ratio below one": (
            lambda _: OnlineGradientPredictor(net, diverge_ratio=0.5),
            ("diverge_ratio",),
        ),
    }
    for case, (call, names) in octor.items():
        out.append(check("online", case, call, names))
    wobble = P[:, 0] + 0.01 * np.sin(np.arange(30))[:, None]
    out.append(check("online", "a huge learning rate is refused step by step",
                     lambda p: p.run_trial(wobble, 1).means, (),
                     lambda: OnlineGradientPredictor(net, "sgd", lr=1e6).fit(train),
                     handled=True))  # fmt: skip
    return out
