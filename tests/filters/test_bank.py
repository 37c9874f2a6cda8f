"""The bank of filters against J separate RLSPAAFilters, and its contract."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from nnrls.filters import (
    FilterDivergenceError,
    FilterResetWarning,
    RLSPAABank,
    RLSPAAConfig,
    RLSPAAFilter,
)

CONFIGS = {
    "default": RLSPAAConfig(lam1=0.99, var_w=1e-3),
    "paper": RLSPAAConfig.paper(lam1=0.99, var_w=1e-3),
    "off": RLSPAAConfig(lam1=0.995, var_w=1e-3, msee="off"),
    "no-drift": RLSPAAConfig.paper(var_w=1e-3, drift=False, window=4),
}


def data(J: int, T: int, n: int = 12, m: int = 9, seed: int = 0) -> tuple[np.ndarray, ...]:
    g = np.random.default_rng(seed)
    phis = np.abs(g.normal(size=(T, J, n)))
    phis[..., -1] = 1.0
    phis[..., :3] = 0.0  # dead units
    thetas = g.normal(scale=0.5, size=(J, m, n))
    zs = np.einsum("jmn,tjn->tjm", thetas, phis) + 0.01 * g.normal(size=(T, J, m))
    masks = g.random((T, J)) > 0.1
    return zs, phis, masks


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_bank_equals_separate_filters(name: str) -> None:
    cfg = CONFIGS[name]
    J, T = 5, 400
    zs, phis, masks = data(J, T)
    theta0 = np.random.default_rng(9).normal(size=(J, 9, 12)) * 0.1
    bank = RLSPAABank(J, 12, 9, theta=theta0, config=cfg)
    singles = [RLSPAAFilter(12, 9, theta=theta0[j], config=cfg) for j in range(J)]
    for t in range(T):
        bank.step(zs[t], phis[t], mask=masks[t])
        for j, f in enumerate(singles):
            f.step(zs[t, j] if masks[t, j] else None, phis[t, j])
    mean, cov = bank.predict_measurement(phis[-1])
    for j, f in enumerate(singles):
        m1, c1 = f.predict_measurement(phis[-1, j])
        scale = np.abs(f.theta).max()
        np.testing.assert_allclose(bank.theta[j], f.theta, rtol=1e-12, atol=1e-12 * scale)
        np.testing.assert_allclose(mean[j], m1, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cov[j], c1, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(
            bank.gain[j], f.gain, rtol=1e-9, atol=1e-12 * np.abs(f.gain).max()
        )
        assert bank.k[j] == f.k


def test_a_bank_of_one_is_the_single_filter() -> None:
    zs, phis, _ = data(1, 200, seed=2)
    bank = RLSPAABank(1, 12, 9, var_w=1e-3)
    f = RLSPAAFilter(12, 9, var_w=1e-3)
    for t in range(200):
        bank.step(zs[t], phis[t])
        f.step(zs[t, 0], phis[t, 0])
    np.testing.assert_allclose(bank.theta[0], f.theta, rtol=1e-12, atol=1e-14)
    assert bank.y is not None and f.y is not None
    np.testing.assert_allclose(bank.y[0], f.y, rtol=1e-10, atol=1e-14)


def test_bad_input_is_refused_and_changes_nothing() -> None:
    zs, phis, _ = data(3, 5)
    bank = RLSPAABank(3, 12, 9, var_w=1e-3)
    bank.step(zs[0], phis[0])
    before = pickle.dumps(bank.state_dict())
    z = zs[1].copy()
    z[1] = np.nan
    with pytest.raises(ValueError, match="pass mask="):
        bank.step(z, phis[1])
    with pytest.raises(ValueError, match=r"phi must have shape \(3, 12\)"):
        bank.step(zs[1], phis[1][:, :5])
    with pytest.raises(ValueError, match="mask must be a boolean"):
        bank.step(zs[1], phis[1], mask=[1, 0, 1])
    assert pickle.dumps(bank.state_dict()) == before
    bank.step(z, phis[1], mask=np.array([True, False, True]))  # the NaN joint is masked
    assert bank.k.tolist() == [2, 1, 2]
    with pytest.raises(ValueError, match="msee"):
        RLSPAABank(2, 3, 3, msee="dense")


def _overflowing(bank: RLSPAABank) -> None:
    """Filter 1's theta at the largest float: its next forecast overflows (set inside:
    the public setter refuses magnitudes over 1e30, as a wound-up state is not)."""
    theta = np.zeros(bank.theta.shape)
    theta[1] = 1e308
    t = bank._t
    t.state = t.post = t.state._replace(theta=theta)
    t.buf = t.prev = None


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_divergence_raises_or_resets_the_joint(backend: str) -> None:
    if backend == "compiled":
        pytest.importorskip("numba")
    zs, phis, _ = data(2, 3)
    cfg = RLSPAAConfig.paper(var_w=1e-3, backend=backend)
    bank = RLSPAABank(2, 12, 9, config=cfg)
    _overflowing(bank)
    before = bank.state_dict()
    with pytest.raises(FilterDivergenceError, match=r"filters \[1\]"):
        bank.step(zs[0], phis[0])
    assert bank.k.tolist() == [0, 0]
    for key, value in bank.state_dict().items():
        np.testing.assert_array_equal(value, before[key])
    reset = RLSPAABank(2, 12, 9, config=cfg.replace(on_divergence="reset"))
    _overflowing(reset)
    with pytest.warns(FilterResetWarning, match="reset"):
        reset.step(zs[0], phis[0])
    assert reset.k.tolist() == [1, 0] and np.isfinite(reset.theta).all()
    twin = pickle.loads(pickle.dumps(reset))
    twin.step(zs[1], phis[1])
    reset.step(zs[1], phis[1])
    np.testing.assert_array_equal(twin.theta, reset.theta)


def test_both_backends_reset_alike() -> None:
    pytest.importorskip("numba")
    zs, phis, _ = data(2, 6)
    banks = []
    for backend in ("numpy", "compiled"):
        cfg = RLSPAAConfig(var_w=1e-3, on_divergence="reset", backend=backend)
        bank = RLSPAABank(2, 12, 9, config=cfg)
        bank.step(zs[0], phis[0])
        _overflowing(bank)
        with pytest.warns(FilterResetWarning, match=r"filters \[1\]"):
            bank.step(zs[1], phis[1])
        for t in range(2, 6):
            bank.step(zs[t], phis[t])
        banks.append(bank)
    a, b = banks
    assert a.n_resets == b.n_resets == 1 and a.k.tolist() == b.k.tolist() == [6, 4]
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-12 * np.abs(a.P).max())


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
@pytest.mark.parametrize("which", ["z", "phi"])
@pytest.mark.parametrize("value", [1e200, -1e31, np.inf, np.nan])
@pytest.mark.parametrize("J", [None, 3])
def test_a_huge_input_is_refused_before_the_step(
    backend: str, which: str, value: float, J: int | None
) -> None:
    if backend == "compiled":
        pytest.importorskip("numba")
    zs, phis, _ = data(3, 3)
    f = RLSPAAFilter(12, 9, J, var_w=1e-3, backend=backend)
    z, phi = (zs[0], phis[0]) if J else (zs[0][0], phis[0][0])
    f.step(z, phi)
    before = f.state_dict()
    z, phi = z.copy(), phi.copy()
    (z if which == "z" else phi).flat[-1] = value
    for call in (f.step, f.update):
        with pytest.raises(ValueError, match=rf"{which} must be finite"):
            call(z, phi)
        for key, val in f.state_dict().items():
            np.testing.assert_array_equal(val, before[key])
    if J:  # a huge row of an unobserved filter is ignored, as a NaN row is
        mask = np.array([True, True, False])
        if which == "z":
            z[:2] = zs[1][:2]
        else:
            phi[:2] = phis[1][:2]
        f.step(z, phi, mask)
        assert f.k.tolist() == [2, 2, 1]


@pytest.mark.parametrize("preset", ["default", "paper", "off"])
def test_the_compiled_bank_equals_the_numpy_bank(preset: str) -> None:
    pytest.importorskip("numba")
    g = np.random.default_rng(5)
    J, n, m = 6, 7, 3
    if preset == "paper":
        cfg = RLSPAAConfig.paper(var_w=1e-3)
    elif preset == "off":
        cfg = RLSPAAConfig(var_w=1e-3, msee="off")
    else:
        cfg = RLSPAAConfig(var_w=1e-3, F0=5.0)
    a = RLSPAABank(J, n, m, config=cfg)
    b = RLSPAABank(J, n, m, config=cfg.replace(backend="compiled"))
    for t in range(120):
        phi = np.abs(g.normal(size=(J, n)))
        z = g.normal(size=(J, m)) * 0.1
        mask = None if t % 17 else g.random(J) > 0.3  # some frames with unseen joints
        a.step(z, phi, mask)
        b.step(z, phi, mask)
        if t % 10 == 0:
            np.testing.assert_allclose(
                b.predict_measurement(phi)[1],
                a.predict_measurement(phi)[1],
                rtol=1e-10,
                atol=1e-14,
            )
    np.testing.assert_allclose(b.theta, a.theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.gain, a.gain, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(b.k, a.k)
    assert a.y is not None and b.y is not None
    np.testing.assert_allclose(b.y, a.y, atol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_the_bank_is_the_filter_with_a_filter_axis(backend: str) -> None:
    if backend == "compiled":
        pytest.importorskip("numba")
    zs, phis, masks = data(3, 30, seed=4)
    a = RLSPAABank(3, 12, 9, var_w=1e-3, backend=backend)
    b = RLSPAAFilter(12, 9, n_filters=3, var_w=1e-3, backend=backend)
    assert type(a).__mro__[1] is RLSPAAFilter and a.shape == b.shape == (3, 9, 12)
    for t in range(30):
        a.step(zs[t], phis[t], masks[t])
        b.predict()  # filterpy's split, the same step
        b.update(zs[t], phis[t], masks[t])
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(a.k, b.k)
    with pytest.raises(ValueError, match="read-only view"):
        a.theta[0, 0, 0] = 1.0
    with pytest.raises(AttributeError, match="can be set are"):
        a.F = np.eye(12)
