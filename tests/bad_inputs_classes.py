# mypy: disable-error-code="misc"
"""Bad inputs of every kind for every predictor class, MEKF and the bank (in the sweep of
tests/bad_inputs.py, one case per class, entry point and kind).

The kinds: a huge finite value (1e200), NaN, inf, a complex number, booleans, a string
where an array is due, a wrong shape. A NaN position is a missing frame (handled); every
other kind must be refused naming the argument, with the state unchanged.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from typing import Any

import numpy as np

from tests.predictor_zoo import BODY_ZOO, ZOO, body_positions, positions, started

_BUILT: dict[str, Any] = {}


def _fresh(name: str) -> Callable[[], Any]:
    def make() -> Any:
        if name not in _BUILT:
            _BUILT[name] = ZOO[name][1]() if name in ZOO else BODY_ZOO[name][1]()
        return pickle.loads(pickle.dumps(_BUILT[name]))

    return make


def _started(name: str) -> Callable[[], Any]:
    return lambda: started(_fresh(name)())


def _cell(kind: str, good: np.ndarray, at: tuple[int, ...]) -> Any:
    """`good` with the cell `at` replaced by a value of `kind` (or reshaped/replaced whole)."""
    if kind == "string":
        return "abc"
    if kind == "wrong shape":
        return good[..., :-1]
    if kind == "booleans":
        return np.ones(good.shape, dtype=bool)
    if kind == "complex":
        out: Any = good.astype(complex)
        out[at] = 1j
        return out
    out = good.copy()
    out[at] = {"huge (1e200)": 1e200, "NaN": np.nan, "inf": np.inf}[kind]
    return out


KINDS = ("huge (1e200)", "NaN", "inf", "complex", "booleans", "string", "wrong shape")


def cases(check: Any) -> list[Any]:
    """The cases; `check` is ``bad_inputs.check``."""
    out = []
    P = positions(25, seed=6)
    for name in sorted(ZOO):
        for kind in KINDS:
            nan = kind == "NaN"
            out.append(check(
                f"class {name}", f"observe(position: {kind})",
                lambda p, k=kind: (p.observe(_cell(k, P[8], (1,))), np.asarray(p.seen, float))[1],
                ("position",), _started(name), handled=nan,
            ))  # fmt: skip
            out.append(check(
                f"class {name}", f"run_trial(positions: {kind})",
                lambda p, k=kind: p.run_trial(_cell(k, P, (12, 1)), 1).means,
                ("positions",), _started(name), handled=nan,
            ))  # fmt: skip

            def adapt(p: Any, k: str = kind) -> Any:
                past = P[5 : 5 + p.n_past]
                target = P[[4 + p.n_past + h for h in p.leads]].ravel()
                return p.adapt(_cell(k, past, (0, 1)), target)

            out.append(check(f"class {name}", f"adapt(past: {kind})", adapt, ("past",),
                             _started(name)))  # fmt: skip
    for name in sorted(BODY_ZOO):
        J = BODY_ZOO[name][2]
        B = body_positions(J, 25)
        for kind in KINDS:
            if kind == "wrong shape":
                continue  # (T, J, 2) is in bad_inputs_more; a joint count is a shape too
            out.append(check(
                f"class {name}", f"run_trial(positions: {kind})",
                lambda p, k=kind, B=B: p.run_trial(_cell(k, B, (12, 0, 1))).means[:10],
                ("positions",), _fresh(name), handled=kind == "NaN",
            ))  # fmt: skip
    from tests.bad_inputs_more import _bank, _mekf

    h, z = np.linspace(-1, 1, 4), np.array([0.1, -0.2])
    phi = np.linspace(0.1, 1, 12).reshape(3, 4)
    for kind in KINDS:
        if kind == "NaN":
            out.append(check("mekf", "step(z: NaN)", lambda f: f.step(_cell("NaN", z, (0,)), h),
                             ("z",), _mekf))  # fmt: skip
        else:
            out.append(check("mekf", f"step(z: {kind})", lambda f, k=kind: f.step(
                _cell(k, z, (0,)), h), ("z",), _mekf))  # fmt: skip
        out.append(check("mekf", f"step(h: {kind})", lambda f, k=kind: f.step(
            z, _cell(k, h, (2,))), ("h",), _mekf))  # fmt: skip
        out.append(check("mekf", f"predict_measurement(h: {kind})",
                         lambda f, k=kind: f.predict_measurement(_cell(k, h, (2,))), ("h",),
                         _mekf))  # fmt: skip
        out.append(check("mekf", f"batch_filter(hs: {kind})", lambda f, k=kind: f.batch_filter(
            np.zeros((3, 2)), _cell(k, np.ones((3, 4)), (1, 2))), ("hs",), _mekf))  # fmt: skip
        if kind != "NaN":  # a NaN row of zs is a missing measurement
            out.append(check("mekf", f"batch_filter(zs: {kind})", lambda f, k=kind: f.batch_filter(
                _cell(k, np.zeros((3, 2)), (1, 0)), np.ones((3, 4))), ("zs",), _mekf))  # fmt: skip
        out.append(check("bank", f"step(z: {kind})", lambda b, k=kind: b.step(
            _cell(k, np.zeros((3, 2)), (1, 0)), phi), ("z",), _bank))  # fmt: skip
        out.append(check("bank", f"step(phi: {kind})", lambda b, k=kind: b.step(
            np.zeros((3, 2)), _cell(k, phi, (1, 0))), ("phi",), _bank))  # fmt: skip
    return out
