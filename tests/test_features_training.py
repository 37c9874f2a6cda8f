"""Feature maps and offline training: torch and numpy agree; authors' weights; files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io

from nnrls.data import find_file, generate_tv, load_authors_windows, make_windows
from nnrls.features import AffineFeatureMap, MLPFeatureMap
from nnrls.filters import RLSPAAConfig, RLSPAAFilter
from nnrls.training import TrainConfig, build_torch_model, train, train_cached

torch = pytest.importorskip("torch")


def small_windows() -> tuple[np.ndarray, np.ndarray]:
    w = make_windows(generate_tv(trials_per_class=4, seed=0))
    return w.S, w.X


@pytest.mark.parametrize(
    "config",
    [
        TrainConfig(epochs=3, progress=False),
        TrainConfig(hidden=(40,), activation="sigmoid", epochs=3, progress=False),
        TrainConfig(epochs=3, normalize=True, targets="offset", progress=False),
        TrainConfig(
            epochs=3, normalize=True, inputs="relative", targets="residual", progress=False
        ),
        TrainConfig(epochs=3, inputs="both", targets="offset", progress=False),
        TrainConfig(epochs=3, normalize=True, inputs="relative", progress=False),
    ],
    ids=["paper", "sigmoid", "offset", "relative-residual", "both-offset", "relative"],
)
def test_numpy_forward_equals_torch(config: TrainConfig) -> None:
    S, X = small_windows()
    model = train(S, X, config)
    fmap = model.feature_map
    # the parameterizations written out independently (N = 3, M = 3)
    P = S[:, :9].reshape(-1, 3, 3)
    rel = (P[:, :2] - P[:, 2:3]).reshape(-1, 6)
    Sin = {
        "absolute": S,
        "relative": np.hstack([rel, S[:, 9:]]),
        "both": np.hstack([S[:, :9], rel, S[:, 9:]]),
    }[config.inputs]
    torch.manual_seed(0)
    net = build_torch_model(Sin.shape[1], X.shape[1], config)
    with torch.no_grad():  # load the exported weights back into a torch model
        linears = [m for m in net if hasattr(m, "weight")]
        for lin, (W, b) in zip(linears, [*fmap.hidden, fmap.last], strict=True):
            lin.weight.copy_(torch.from_numpy(W.T))
            lin.bias.copy_(torch.from_numpy(b))
        if fmap.input_mean is not None and fmap.input_scale is not None:
            Sin = (Sin - fmap.input_mean) / fmap.input_scale
        y = net(torch.from_numpy(Sin)).numpy()
    if fmap.output_scale is not None and fmap.output_mean is not None:
        y = y * fmap.output_scale + fmap.output_mean
    if fmap.targets == "offset":
        y = y + np.tile(P[:, 2], 3)
    elif fmap.targets == "residual":
        v = P[:, 2] - P[:, 1]
        y = y + np.hstack([P[:, 2] + h * v for h in (1, 2, 3)])
    np.testing.assert_allclose(fmap.forward(S), y, rtol=1e-6, atol=1e-9)
    assert fmap.n_features == config.hidden[-1] + 1
    assert fmap.initial_theta().shape == (9, fmap.n_features)
    single = fmap.phi(S[0])
    np.testing.assert_allclose(single, fmap.phi(S)[0], rtol=1e-12, atol=1e-14)
    assert single[-1] == 1.0


def test_training_reduces_the_loss_and_is_deterministic() -> None:
    S, X = small_windows()
    cfg = TrainConfig(epochs=30, progress=False, seed=3)
    a = train(S, X, cfg)
    b = train(S, X, cfg)
    assert a.loss_history[-1] < a.loss_history[0] / 20
    assert a.loss_history == b.loss_history
    np.testing.assert_array_equal(a.feature_map.last[0], b.feature_map.last[0])
    val = train(S, X, TrainConfig(epochs=5, validation_fraction=0.2, progress=False))
    assert len(val.val_history) == 5


def test_save_and_load_are_exact(tmp_path: Path) -> None:
    S, X = small_windows()
    fmap = train(
        S, X, TrainConfig(epochs=2, normalize=True, targets="offset", progress=False)
    ).feature_map
    path = fmap.save(tmp_path / "net")
    back = MLPFeatureMap.load(path)
    np.testing.assert_array_equal(back.forward(S), fmap.forward(S))
    np.testing.assert_array_equal(back.initial_theta(), fmap.initial_theta())
    assert back.meta["architecture"]["hidden"] == [40, 40]
    assert back.meta["training"]["epochs"] == 2 and "nnrls_version" in back.meta


def test_cache_trains_once(tmp_path: Path) -> None:
    S, X = small_windows()
    cfg = TrainConfig(epochs=2, progress=False)
    first, loaded = train_cached(S, X, cfg, name="tv", cache=tmp_path)
    assert not loaded
    second, loaded = train_cached(S, X, cfg, name="tv", cache=tmp_path)
    assert loaded
    np.testing.assert_array_equal(first.forward(S), second.forward(S))
    _, loaded = train_cached(S, X * 2, cfg, name="tv", cache=tmp_path)
    assert not loaded  # other data, other key


def test_sigmoid_network_shape() -> None:
    S, X = small_windows()
    model = train(S, X, TrainConfig(hidden=(40,), activation="sigmoid", epochs=1, progress=False))
    fmap = model.feature_map
    assert fmap.activation == "sigmoid" and len(fmap.hidden) == 1 and fmap.n_features == 41


def test_affine_map_and_input_validation() -> None:
    fm = AffineFeatureMap(n_inputs=11, n_outputs=9)
    assert fm.phi(np.ones(11)).shape == (12,)
    with pytest.raises(ValueError, match=r"s must have shape \(11,\) or \(batch, 11\)"):
        fm.phi(np.ones(10))
    with pytest.raises(ValueError, match="s must be finite"):
        fm.phi(np.full(11, np.nan))


def test_authors_kinect_network_without_adaptation(data_dir: Path) -> None:
    fmap = MLPFeatureMap.from_authors("kinect")
    w = load_authors_windows("kinect")
    assert w.test_S is not None and w.test_X is not None
    msee = float(np.mean((100.0 * (fmap.forward(w.test_S) - w.test_X)) ** 2))
    assert msee == pytest.approx(
        5.435, abs=5e-4
    )  # cm^2, the authors' data2 network on their test windows
    assert len(fmap.dead_units(w.train_S)) == 14
    for name in ("cmu", "tv", "ti"):
        assert MLPFeatureMap.from_authors(name).n_features == 41


def test_authors_kinect_rls_run_is_reproduced(data_dir: Path) -> None:
    """theta0 = 0, F0 = 1e4, lam1 = 0.998; each error recorded after its own update."""
    fmap = MLPFeatureMap.from_authors("kinect")
    w = load_authors_windows("kinect")
    stored = scipy.io.loadmat(
        find_file("Human-Motion-Prediction/results/RLS/rls_kinect_error.mat")
    )["error"]
    phis = fmap.phi(w.train_S)
    plain = RLSPAAFilter(41, 9, config=RLSPAAConfig.authors(msee="off"))
    guarded = RLSPAAFilter(
        41, 9, config=RLSPAAConfig.authors(msee="off"), anti_windup="regularized"
    )
    ours = np.empty_like(stored)
    for k in range(len(phis)):
        plain.step(w.train_X[k], phis[k])
        guarded.step(w.train_X[k], phis[k])
        ours[k] = w.train_X[k] - plain.theta @ phis[k]
    assert np.max(np.abs(ours[:5100] - stored[:5100])) < 1e-10
    # the 14 dead units are never excited: F winds up like lam1^-k in their directions
    dead = fmap.dead_units(w.train_S)
    assert np.max(np.diag(plain.gain)[dead]) > 1e4 * 0.998 ** (-len(phis)) * 0.5
    assert np.linalg.eigvalsh(guarded.gain)[-1] <= 1e4 * (1 + 1e-9)


def test_training_leaves_torch_global_state_as_found() -> None:
    torch = pytest.importorskip("torch")
    torch.use_deterministic_algorithms(False)
    torch.manual_seed(123)
    state = torch.random.get_rng_state().clone()
    rng = np.random.default_rng(0)
    S = np.column_stack([rng.normal(size=(50, 2)), np.ones(50)])
    train(S, S[:, :1], TrainConfig(hidden=(4,), epochs=2, progress=False))
    assert not torch.are_deterministic_algorithms_enabled()
    assert torch.equal(torch.random.get_rng_state(), state)


@pytest.mark.parametrize(
    ("activation", "hidden", "weight_decay", "single"),
    [("relu", (40, 40), 0.0, False), ("tanh", (7,), 1e-3, False),
     ("sigmoid", (5, 6, 4), 0.0, False), ("relu", (8, 8), 1e-4, True)],
)  # fmt: skip
def test_written_out_backprop_and_adam_equal_autograd_and_torch_adam(
    activation: str, hidden: tuple[int, ...], weight_decay: float, single: bool
) -> None:
    """The training loop's back-propagation and Adam against autograd and
    ``torch.optim.Adam(foreach=True)``, the independent reference: equal, bitwise, over
    steps of batches of varying size (the last batch of an epoch is shorter). `single`:
    float32 against torch's default (single-tensor) Adam, as siMLPe's training uses it."""
    from nnrls.training import _Adam, _layers, _loss_and_grads

    cfg = TrainConfig(hidden=hidden, activation=activation)  # type: ignore[arg-type]
    torch.manual_seed(1)
    dtype = torch.float32 if single else torch.float64
    ours = build_torch_model(11, 9, cfg).to(dtype)
    ref = build_torch_model(11, 9, cfg).to(dtype)
    ref.load_state_dict(ours.state_dict())
    opt = torch.optim.Adam(ref.parameters(), lr=1e-3, weight_decay=weight_decay,
                           foreach=not single)  # fmt: skip
    layers = _layers(ours)
    adam = _Adam([p for wb in layers for p in wb], 1e-3, weight_decay)
    gen = torch.Generator().manual_seed(2)
    for rows in [50, 50, 13, 50, 1, 50, 50, 37]:
        x = torch.randn(rows, 11, generator=gen, dtype=dtype)
        y = torch.randn(rows, 9, generator=gen, dtype=dtype)
        opt.zero_grad()
        loss_ref = torch.nn.functional.mse_loss(ref(x), y)
        loss_ref.backward()
        opt.step()
        with torch.no_grad():
            loss, grads = _loss_and_grads(layers, activation, x, y)
            adam.step(grads)
        assert float(loss) == float(loss_ref.detach())
        for g, p in zip(grads, ref.parameters(), strict=True):
            assert p.grad is not None and torch.equal(g, p.grad)
        for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
            assert torch.equal(a, b)


def test_training_equals_the_autograd_loop_it_replaces() -> None:
    """:func:`train` end to end against the loop it replaced (autograd, torch's Adam,
    batches indexed from the shuffled order), written here as the reference."""
    S, X = small_windows()
    cfg = TrainConfig(epochs=3, progress=False, seed=4)
    got = train(S, X, cfg).feature_map
    order = np.random.default_rng(cfg.seed).permutation(S.shape[0])
    St, Yt = torch.from_numpy(S[order]), torch.from_numpy(X[order])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = build_torch_model(S.shape[1], X.shape[1], cfg)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, foreach=True)
        gen = torch.Generator().manual_seed(cfg.seed)
        for _ in range(cfg.epochs):
            perm = torch.randperm(St.shape[0], generator=gen)
            for start in range(0, St.shape[0], cfg.batch_size):
                idx = perm[start : start + cfg.batch_size]
                opt.zero_grad()
                torch.nn.functional.mse_loss(model(St[idx]), Yt[idx]).backward()
                opt.step()
    linears = [m for m in model if hasattr(m, "weight")]
    np.testing.assert_array_equal(got.last[0], linears[-1].weight.detach().numpy().T)
    np.testing.assert_array_equal(got.last[1], linears[-1].bias.detach().numpy())
    for (W, b), m in zip(got.hidden, linears[:-1], strict=True):
        np.testing.assert_array_equal(W, m.weight.detach().numpy().T)
        np.testing.assert_array_equal(b, m.bias.detach().numpy())
