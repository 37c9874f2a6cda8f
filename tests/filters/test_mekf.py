"""MEKF against independent references: finite differences and torch for its Jacobian,
RLS-PAA for its last-layer special case, a literal dense EKF, and its own pure step."""

from __future__ import annotations

import itertools
import pickle
from typing import Any

import numpy as np
import pytest

from nnrls.filters import RLSPAAConfig, RLSPAAFilter
from nnrls.filters.mekf import MEKFFilter, jacobian, mekf_step


def _layers(
    rng: np.random.Generator, sizes: tuple[int, ...] = (5, 7, 6, 3)
) -> list[tuple[np.ndarray, np.ndarray]]:
    return [
        (rng.normal(size=(a, b)) / np.sqrt(a), rng.normal(size=b) * 0.1)
        for a, b in itertools.pairwise(sizes)
    ]


@pytest.mark.parametrize("activation", ["relu", "sigmoid", "tanh"])
def test_jacobian_equals_finite_differences(rng: np.random.Generator, activation: str) -> None:
    f = MEKFFilter(_layers(rng), activation, adapt="all", output_scale=[1.0, 2.0, 0.5])
    h = rng.normal(size=5)
    x = f.x.copy()
    _, H = jacobian(f.consts, x, h)
    eps = 1e-6
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        num = (jacobian(f.consts, x + d, h)[0] - jacobian(f.consts, x - d, h)[0]) / (2 * eps)
        np.testing.assert_allclose(H[:, i], num, rtol=1e-5, atol=1e-7)


def test_jacobian_equals_torch_autograd(rng: np.random.Generator) -> None:
    torch = pytest.importorskip("torch")
    layers = _layers(rng)
    f = MEKFFilter(layers, "tanh", adapt=2)
    h = rng.normal(size=5)
    y, H = jacobian(f.consts, f.x, h)
    Ws = [torch.tensor(W, requires_grad=True) for W, _ in layers]
    bs = [torch.tensor(b, requires_grad=True) for _, b in layers]
    a = torch.tensor(h)
    for i, (W, b) in enumerate(zip(Ws, bs, strict=True)):
        a = a @ W + b
        if i < len(Ws) - 1:
            a = torch.tanh(a)
    np.testing.assert_allclose(a.detach().numpy(), y, atol=1e-12)
    for k in range(3):
        grads = torch.autograd.grad(a[k], [Ws[1], bs[1], Ws[2], bs[2]], retain_graph=True)
        # our order: layer by layer, unit by unit: [W[:, o], b[o]]
        want = np.concatenate([
            np.column_stack([grads[0].numpy().T, grads[1].numpy()]).ravel(),
            np.column_stack([grads[2].numpy().T, grads[3].numpy()]).ravel(),
        ])  # fmt: skip
        np.testing.assert_allclose(H[k], want, atol=1e-12)


def test_last_layer_mekf_is_rls_with_forgetting(rng: np.random.Generator) -> None:
    layers = _layers(rng)
    r, F0, lam = 0.01, 0.5, 0.99
    n = 7  # last hidden width 6, plus the bias
    mekf = MEKFFilter(layers, adapt=1, blocks="joint", P0=r * F0, lam=lam, R=r, anti_windup=None)
    W, b = layers[-1]
    cfg = RLSPAAConfig.paper(F0=lam * F0, lam1=lam, lam2=1.0, var_w=r)
    rls = RLSPAAFilter(n, 3, theta=np.column_stack([W.T, b]), config=cfg)
    for _ in range(300):
        h = rng.normal(size=5)
        phi = jacobian(mekf.consts, mekf.x, h)[1][0, :n]  # dy_0 / d[W[:, 0], b_0] = [a, 1]
        z = rng.normal(size=3) * 0.3
        mekf.step(z, h)
        rls.step(z, phi)
    np.testing.assert_allclose(mekf.x.reshape(3, n), rls.theta, rtol=0, atol=1e-10)
    np.testing.assert_allclose(mekf.P, r * np.kron(np.eye(3), rls.gain) / lam, rtol=1e-9)


def test_joint_blocks_equal_a_literal_dense_ekf(rng: np.random.Generator) -> None:
    layers = _layers(rng)
    f = MEKFFilter(layers, "tanh", adapt=2, blocks="joint", P0=0.05, lam=0.995, R=0.1,
                   Q=1e-4, anti_windup=None)  # fmt: skip
    x = f.x.copy()
    P = 0.05 * np.eye(x.size)
    R = 0.1 * np.eye(3)
    for _ in range(40):
        h, z = rng.normal(size=5), rng.normal(size=3)
        y, H = jacobian(f.consts, x, h)
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z - y)
        P = (P - K @ H @ P + 1e-4 * np.eye(x.size)) / 0.995
        f.step(z, h)
    np.testing.assert_allclose(f.x, x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f.P, P, rtol=1e-8, atol=1e-12)


def test_neuron_blocks_on_the_last_layer_equal_the_joint_block(rng: np.random.Generator) -> None:
    # with R = r I the joint P stays I (x) F: block diagonal by output unit
    layers = _layers(rng)
    a = MEKFFilter(layers, adapt=1, blocks="joint", R=0.1)
    b = MEKFFilter(layers, adapt=1, blocks="neuron", R=0.1)
    for _ in range(60):
        h, z = rng.normal(size=5), rng.normal(size=3)
        a.step(z, h)
        b.step(z, h)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, atol=1e-12)


def test_pure_step_and_class_agree_and_batch_equals_a_loop(rng: np.random.Generator) -> None:
    layers = _layers(rng)
    hs, zs = rng.normal(size=(30, 5)), rng.normal(size=(30, 3))
    zs[7] = np.nan
    f = MEKFFilter(layers, adapt=2, mu_v=0.5, mu_p=0.3, k_p=2)
    res = f.batch_filter(zs, hs)
    g = MEKFFilter(layers, adapt=2, mu_v=0.5, mu_p=0.3, k_p=2)
    s = g.state
    for t in range(30):
        z = zs[t] if np.isfinite(zs[t]).all() else None
        s = mekf_step(g.consts, s, z, hs[t])[0]
        g.step(z, hs[t])
        np.testing.assert_array_equal(res.xs[t], g.x)
    np.testing.assert_array_equal(s.x, f.x)
    assert res.passes[7] == 0 and res.passes.sum() == 29
    copy = pickle.loads(pickle.dumps(f))
    f.step(zs[0], hs[0])
    copy.step(zs[0], hs[0])
    np.testing.assert_array_equal(copy.x, f.x)


def test_ema_of_the_step_follows_its_definition(rng: np.random.Generator) -> None:
    layers = _layers(rng)
    plain = MEKFFilter(layers, adapt=1, blocks="joint")
    ema = MEKFFilter(layers, adapt=1, blocks="joint", mu_v=0.25)
    h1, z1 = rng.normal(size=5), rng.normal(size=3)
    plain.step(z1, h1)
    ema.step(z1, h1)  # the first EMA step is the step itself
    np.testing.assert_allclose(ema.x, plain.x)
    v1 = ema.x - ema.x0
    h2, z2 = rng.normal(size=5), rng.normal(size=3)
    probe = pickle.loads(pickle.dumps(ema))
    probe.consts = MEKFFilter(layers, adapt=1, blocks="joint").consts  # the raw step
    probe.step(z2, h2)
    raw = probe.x - ema.x
    ema.step(z2, h2)
    np.testing.assert_allclose(ema.x - (ema.x0 + v1), 0.25 * v1 + 0.75 * raw, atol=1e-14)


def test_multi_epoch_counts_its_passes(rng: np.random.Generator) -> None:
    layers = _layers(rng)
    f = MEKFFilter(layers, adapt=1, multi_epoch=(0.01, 1.0))
    h = rng.normal(size=5)
    y = jacobian(f.consts, f.x, h)[0]
    f.step(y + 0.01, h)  # cost 1e-4: one pass
    assert f.k == 1
    f.step(y + 0.5, h)  # cost 0.25: two passes
    assert f.k == 3
    x = f.x.copy()
    f.step(y + 10.0, h)  # an outlier: no pass
    assert f.k == 3 and np.array_equal(f.x, x)


def test_stabilised_forgetting_bounds_p_with_dead_units(rng: np.random.Generator) -> None:
    layers = _layers(rng)
    W, b = layers[1]
    W[:, :2], b[:2] = 0.0, -1.0  # two dead ReLU units: never excited
    safe = MEKFFilter(layers, adapt=2, P0=0.1, lam=0.98)
    paper = MEKFFilter(layers, adapt=2, P0=0.1, lam=0.98, anti_windup=None)
    for _ in range(400):
        h, z = rng.normal(size=5), rng.normal(size=3) * 0.1
        safe.step(z, h)
        paper.step(z, h)
    assert np.linalg.eigvalsh(safe.P).max() <= 0.1 * (1 + 1e-9)
    assert np.abs(paper.P).max() > 300  # plain forgetting winds up: 0.1 / 0.98^400 = 324
    assert np.isfinite(safe.x).all()


def test_bad_input_raises_clearly_and_leaves_the_state(rng: np.random.Generator) -> None:
    f = MEKFFilter(_layers(rng), adapt=2)
    before = f.x.copy()
    with pytest.raises(ValueError, match="z"):
        f.step(np.zeros(4), np.zeros(5))
    with pytest.raises(ValueError, match="h"):
        f.step(np.zeros(3), np.full(5, np.nan))
    np.testing.assert_array_equal(f.x, before)
    bad_options: list[dict[str, Any]] = [
        {"adapt": 9}, {"blocks": "rows"}, {"lam": 0.0}, {"P0": -1.0},
        {"multi_epoch": (2.0, 1.0)}, {"anti_windup": "trace"}, {"mu_v": 1.0},
    ]  # fmt: skip
    for kwargs in bad_options:
        with pytest.raises(ValueError):
            MEKFFilter(_layers(rng), **kwargs)
    with pytest.raises(ValueError, match="layers"):
        MEKFFilter([(np.zeros((3, 2)), np.zeros(2)), (np.zeros((4, 1)), np.zeros(1))])
    # absurd scales are refused where they enter (the one magnitude check), before any
    # step could overflow (they used to reach the health check)
    with pytest.raises(ValueError, match="P0 must be in"):
        MEKFFilter(_layers(rng), adapt=1, R=1e-300, P0=1e300)
    big = MEKFFilter(_layers(rng), adapt=1, R=1e-300, P0=1e30, on_divergence="raise")
    with pytest.raises(ValueError, match="h must be finite with magnitude"):
        big.step(np.full(3, 1.0), rng.normal(size=5) * 1e100)
    with pytest.raises(ValueError, match="z must be finite with magnitude"):
        big.step(np.full(3, 1e300), rng.normal(size=5))
    assert big.k == 0


def test_whitened_last_layer_makes_neuron_blocks_exact(rng: np.random.Generator) -> None:
    # a full R: in output units neuron blocks are an approximation; with the last layer
    # written in whitened units (output = L z, R = L L^T) they equal the joint EKF
    layers = _layers(rng)
    A = rng.normal(size=(3, 3))
    R = A @ A.T + 0.1 * np.eye(3)
    L = np.linalg.cholesky(R)
    W, b = layers[-1]
    Az = np.linalg.solve(L, np.column_stack([W.T, b]))
    white = [*layers[:-1], (Az[:, :-1].T, Az[:, -1])]
    joint = MEKFFilter(layers, adapt=1, blocks="joint", R=R, P0=0.3)
    neuron = MEKFFilter(white, adapt=1, blocks="neuron", R=R, P0=0.3, output_matrix=L)
    joint_white = MEKFFilter(white, adapt=1, blocks="joint", R=R, P0=0.3, output_matrix=L)
    for _ in range(50):
        h, z = rng.normal(size=5), rng.normal(size=3)
        for f in (joint, neuron, joint_white):
            f.step(z, h)
        np.testing.assert_allclose(neuron.predict_measurement(h)[0],
                                   joint_white.predict_measurement(h)[0], atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(neuron.x, joint_white.x, atol=1e-12)
    np.testing.assert_allclose(neuron.P, joint_white.P, atol=1e-12)
    h = rng.normal(size=5)
    assert joint.predict_measurement(h)[0].shape == (3,)  # the unwhitened one still runs
