"""The compiled backend (numba) against the numpy reference."""

from __future__ import annotations

import copy
import pickle
import warnings

import numpy as np
import pytest

from nnrls.filters import FilterDivergenceError, RLSPAAConfig, RLSPAAFilter
from nnrls.filters.rls_paa_kernel import available

pytestmark = pytest.mark.skipif(not available(), reason="numba is not installed")

CONFIGS = {
    "default": RLSPAAConfig(lam1=0.99),
    "paper": RLSPAAConfig.paper(lam1=0.99),
    "default-off": RLSPAAConfig(lam1=0.99, msee="off"),
    "paper-off": RLSPAAConfig.paper(lam1=0.99, msee="off"),
}


def inputs(T: int, seed: int = 0, dead: int = 14) -> tuple[np.ndarray, np.ndarray]:
    g = np.random.default_rng(seed)
    phis = np.column_stack([np.maximum(g.normal(size=(T, 40)), 0.0), np.ones(T)])
    phis[:, :dead] = 0.0  # dead units, as in the authors' networks
    theta = g.normal(scale=0.5, size=(9, 41))
    zs = phis @ theta.T + 0.01 * g.normal(size=(T, 9))
    return zs, phis


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_compiled_equals_numpy_over_100000_steps(name: str) -> None:
    cfg = CONFIGS[name]
    T = 100_000 if name == "default" else 20_000
    zs, phis = inputs(T)
    a = RLSPAAFilter(41, 9, config=cfg)
    b = RLSPAAFilter(41, 9, config=cfg.replace(backend="compiled"))
    worst = 0.0
    for t in range(T):
        a.step(zs[t], phis[t])
        b.step(zs[t], phis[t])
        if t % 5000 == 0 or t == T - 1:
            ma, ca = a.predict_measurement(phis[t])
            mb, cb = b.predict_measurement(phis[t])
            worst = max(worst, rel(mb, ma), rel(cb, ca), rel(b.theta, a.theta))
    assert worst < 1e-12, worst
    np.testing.assert_allclose(
        b.gain, a.gain, rtol=1e-10, atol=1e-12 * float(np.abs(a.gain).max())
    )
    assert a.y is not None and b.y is not None
    np.testing.assert_allclose(b.y, a.y, rtol=1e-9, atol=1e-13)
    assert a.k == b.k == T


def test_compiled_keeps_the_filter_api() -> None:
    zs, phis = inputs(200)
    a = RLSPAAFilter(41, 9)
    b = RLSPAAFilter(41, 9, backend="compiled")
    for t in range(100):
        a.step(zs[t], phis[t])
        b.step(zs[t], phis[t])
    # separate predict and update, a missing measurement, snapshots, persistence
    for f in (a, b):
        f.predict()
        f.update(zs[100], phis[100])
        f.step(None, phis[101])
        f.step(zs[102], phis[102])
    np.testing.assert_allclose(b.theta, a.theta, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.gain_prior, a.gain_prior, rtol=1e-12)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-10, atol=1e-18)
    c = RLSPAAFilter(41, 9, backend="compiled")
    c.load_state_dict(b.state_dict())
    d = pickle.loads(pickle.dumps(b))
    for f in (a, b, c, d):
        f.step(zs[103], phis[103])
    np.testing.assert_array_equal(c.theta, b.theta)
    np.testing.assert_array_equal(d.theta, b.theta)
    assert b.config.backend == "compiled"


def test_compiled_validation_and_health() -> None:
    b = RLSPAAFilter(41, 9, backend="compiled")
    zs, phis = inputs(5)
    b.step(zs[0], phis[0])
    before = b.state_dict()
    bad = phis[1].copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="phi must be finite"):
        b.step(zs[1], bad)
    with pytest.raises(ValueError, match=r"z must have shape \(9,\)"):
        b.step(zs[1][:3], phis[1])
    for value in (np.inf, 1e31):  # values the kernel checks: named, nothing changed
        z = zs[1].copy()
        z[2] = value
        with pytest.raises(ValueError, match="z must be finite"):
            b.step(z, phis[1])
    after = b.state_dict()
    for key, v in before.items():
        assert np.array_equal(after[key], v) if isinstance(v, np.ndarray) else after[key] == v
    plain = RLSPAAFilter(41, 9, config=RLSPAAConfig.paper(lam1=0.5, backend="compiled"))
    z2, p2 = inputs(3000, dead=14)
    with pytest.raises(FilterDivergenceError), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for t in range(3000):
            plain.step(z2[t], p2[t])
    assert np.isfinite(plain.theta).all()


def test_compiled_takes_a_step_noise_and_masks_as_numpy_does() -> None:
    b = RLSPAAFilter(4, 2, backend="compiled")
    a = RLSPAAFilter(4, 2)
    g = np.random.default_rng(1)
    for t in range(30):
        phi, z = np.append(g.normal(size=3), 1.0), g.normal(size=2)
        R = 0.2 * np.array(a.W) if t == 10 else None
        a.step(z, phi, R=R)
        b.step(z, phi, R=R)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-10, atol=1e-16)
    np.testing.assert_allclose(b.theta, a.theta, rtol=1e-12, atol=1e-15)


def test_the_compiled_step_never_changes_what_it_handed_out() -> None:
    """The kernel reuses its buffers only once nothing can see them (views, copies)."""
    pytest.importorskip("numba")
    g = np.random.default_rng(4)
    f = RLSPAAFilter(6, 3, var_w=1e-3, backend="compiled")
    kept = []
    for _ in range(12):
        phi = np.append(np.abs(g.normal(size=5)), 1.0)
        f.step(g.normal(size=3), phi)
        kept.append([(v, np.array(v)) for v in (f.theta, f.S, f.N, f.x_prior, f.gain_vector)])
    for views in kept:
        for view, value in views:
            np.testing.assert_array_equal(view, value)
    twin = copy.deepcopy(f)
    for _ in range(5):
        phi = np.append(np.abs(g.normal(size=5)), 1.0)
        z = g.normal(size=3)
        f.step(z, phi)
        twin.step(z, phi)
    np.testing.assert_array_equal(f.theta, twin.theta)
    np.testing.assert_array_equal(f.P, twin.P)
