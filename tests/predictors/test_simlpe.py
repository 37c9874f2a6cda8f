"""siMLPe: numpy forward against torch, the DCT, the static and adaptive predictors."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from nnrls.data.body import BodySet, BodyTrial
from nnrls.evaluation.body import build_body_method
from nnrls.evaluation.body_simlpe import select_simlpe
from nnrls.predictors.simlpe import (
    SiMLPePredictor,
    SiMLPeRLSPredictor,
    SiMLPeWeights,
    dct_matrix,
    windows,
)
from nnrls.training_simlpe import (
    SiMLPeConfig,
    build_simlpe,
    export_simlpe,
    train_simlpe,
    train_simlpe_cached,
)

LEADS = (1, 3, 6)
TINY = SiMLPeConfig(n_blocks=2, iterations=30, batch=16, seed=3)


def _bodies(rng: np.random.Generator, n: int = 4, T: int = 40, J: int = 3) -> BodySet:
    t = np.arange(T)[:, None, None] / 10.0
    trials = []
    for i in range(n):
        phase = rng.uniform(0, 6, size=(1, J, 3))
        P = 0.1 * np.sin(t * (1.0 + 0.2 * i) + phase) + 0.01 * rng.normal(size=(T, J, 3))
        trials.append(BodyTrial(P, 1, f"t{i}", tuple(f"j{k}" for k in range(J)),
                                meta={"group": f"g{i % 2}"}))  # fmt: skip
    return BodySet(trials, "synthetic-body")


def _weights(rng: np.random.Generator, N: int = 5, J: int = 3) -> SiMLPeWeights:
    torch = pytest.importorskip("torch")
    model = build_simlpe(N, J, LEADS, 3)
    gen = torch.Generator().manual_seed(int(rng.integers(1000)))
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(0.3 * torch.randn(p.shape, generator=gen, dtype=torch.float64))
    return export_simlpe(model, LEADS)


def test_dct_round_trip_and_the_official_inverse() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 4, 10):
        C = dct_matrix(n)
        x = rng.normal(size=(n, 7))
        np.testing.assert_allclose(C.T @ (C @ x), x, atol=1e-12)
        np.testing.assert_allclose(np.linalg.inv(C), C.T, atol=1e-12)
    with pytest.raises(ValueError, match="n must"):
        dct_matrix(0)


def test_numpy_forward_equals_torch_forward(rng: np.random.Generator) -> None:
    torch = pytest.importorskip("torch")
    model = build_simlpe(5, 3, LEADS, 3)
    gen = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(0.3 * torch.randn(p.shape, generator=gen, dtype=torch.float64))
    w = export_simlpe(model, LEADS)
    X = rng.normal(size=(6, 5, 3, 3))
    ref = model(torch.tensor(X)).detach().numpy()  # (B, H, J, 3): frames 1..h_L
    ref = ref[:, np.asarray(LEADS) - 1].transpose(0, 2, 1, 3).reshape(6, 3, 9)
    got = w.forward(X)
    assert np.abs(got - ref).max() < 1e-10
    assert np.abs(ref).max() > 0.1  # not a trivial (zero) network
    assert w.n_parameters == sum(p.numel() for p in model.parameters())


def test_weights_save_load_and_shapes(rng: np.random.Generator, tmp_path: Path) -> None:
    w = _weights(rng)
    w.save(tmp_path / "w.npz")
    w2 = SiMLPeWeights.load(tmp_path / "w.npz")
    X = rng.normal(size=(2, 5, 3, 3))
    np.testing.assert_array_equal(w.forward(X), w2.forward(X))
    with pytest.raises(ValueError, match="windows must"):
        w.features(X[:, :4])
    (tmp_path / "bad.npz").write_bytes(b"nope")
    with pytest.raises(ValueError):
        SiMLPeWeights.load(tmp_path / "bad.npz")


def test_training_is_seeded_and_cached(rng: np.random.Generator, tmp_path: Path) -> None:
    pytest.importorskip("torch")
    P, Y = windows(_bodies(rng), 5, LEADS)
    a = train_simlpe(P, Y, LEADS, TINY)
    b = train_simlpe(P, Y, LEADS, TINY)
    np.testing.assert_array_equal(a.w_blocks, b.w_blocks)
    c, loaded = train_simlpe_cached(P, Y, LEADS, TINY, cache=tmp_path)
    d, loaded2 = train_simlpe_cached(P, Y, LEADS, TINY, cache=tmp_path)
    assert (loaded, loaded2) == (False, True)
    np.testing.assert_array_equal(c.w_out, d.w_out)
    np.testing.assert_array_equal(a.w_out, c.w_out)


def test_simlpe_and_simlpe_rls_on_a_synthetic_set(rng: np.random.Generator) -> None:
    pytest.importorskip("torch")
    train = _bodies(rng)
    P, Y = windows(train, 5, LEADS)
    w = train_simlpe(P, Y, LEADS, TINY)
    test = _bodies(np.random.default_rng(1), n=2)[0].positions
    static = SiMLPePredictor(w).fit(train)
    res = static.run_trial(test)
    assert res.means.shape == (40 - 5 - 6 + 1, 3, 9)
    assert res.covs.shape == (res.means.shape[0], 3, 3, 3, 3)
    assert np.isfinite(res.means).all() and np.isfinite(res.covs).all()
    # a gain of ~0: the adaptive network is the static one
    frozen = SiMLPeRLSPredictor(w, F0=1e-14).fit(train).run_trial(test)
    np.testing.assert_allclose(frozen.means, res.means, atol=1e-9)
    # adaptation: only the last layer moves, the frozen arrays are untouched
    before = {k: np.array(getattr(w, k)) for k in ("w_in", "w_blocks", "ln_alpha", "w_out")}
    adapt = SiMLPeRLSPredictor(w, F0=10.0, lam1=0.99).fit(train)
    out = adapt.run_trial(test)
    assert adapt.bank is not None
    assert not np.allclose(adapt.bank.theta, w.last_layer()[None])
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(w, k), v)
    assert np.isfinite(out.means).all() and not np.allclose(out.means, res.means)
    # the evaluation's registry builds both
    assert build_body_method("simlpe", w, train, None).name == "simlpe"
    with pytest.raises(ValueError, match="selection"):
        build_body_method("simlpe-rls", w, train, None)


def test_a_refused_input_leaves_the_state_unchanged(rng: np.random.Generator) -> None:
    w = _weights(rng)
    train = _bodies(rng)
    pred = SiMLPeRLSPredictor(w, F0=1.0, reset="keep").fit(train)
    pred.run_trial(train[0].positions)
    assert pred.bank is not None
    theta = pred.bank.theta.copy()
    bad = train[1].positions.copy()
    bad[7, 1, 0] = np.inf
    with pytest.raises(ValueError, match="infinite"):
        pred.run_trial(bad)
    with pytest.raises(ValueError, match="joints"):
        pred.run_trial(train[1].positions[:, :2])
    with pytest.raises(TypeError, match="label"):
        pred.run_trial(train[1].positions, label=1.5)  # type: ignore[arg-type]
    np.testing.assert_array_equal(pred.bank.theta, theta)
    with pytest.raises(TypeError, match="weights"):
        SiMLPePredictor("w")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="scales"):
        SiMLPeRLSPredictor(w, scales=[1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="var_w"):
        SiMLPeRLSPredictor(w, var_w=np.eye(3)).run_trial(train[0].positions)
    with pytest.raises(ValueError, match="cov is not set"):
        SiMLPePredictor(w).run_trial(train[0].positions)


def test_pickling_round_trip_and_missing_frames(rng: np.random.Generator) -> None:
    w = _weights(rng)
    train = _bodies(rng)
    pred = SiMLPeRLSPredictor(w, F0=1.0, reset="keep").fit(train)
    pred.run_trial(train[0].positions)
    twin = pickle.loads(pickle.dumps(pred))
    P = train[1].positions.copy()
    P[12:14, 2] = np.nan  # a dropout: stand-ins, no score there
    a, b = pred.run_trial(P), twin.run_trial(P)
    np.testing.assert_array_equal(a.means, b.means)
    assert not a.valid.all() and np.isfinite(a.means).all()


def test_selection_chooses_from_the_grid(rng: np.random.Generator) -> None:
    pytest.importorskip("torch")
    train = _bodies(rng, n=4)
    nets = {}
    for f in range(2):
        P, Y = windows(BodySet([t for i, t in enumerate(train) if i % 2 != f], train.name),
                       5, LEADS)  # fmt: skip
        nets[f] = train_simlpe(P, Y, LEADS, TINY)
    from nnrls.evaluation import body_simlpe
    from nnrls.evaluation.body_selection import ACI_STEPS

    old = dict(body_simlpe.SIMLPE_HISTORY)
    body_simlpe.SIMLPE_HISTORY["synthetic-body"] = 5
    try:
        sel = select_simlpe(train, nets, 2, quick=True)
    finally:
        body_simlpe.SIMLPE_HISTORY.clear()
        body_simlpe.SIMLPE_HISTORY.update(old)
    assert sel.adaptation in body_simlpe.QUICK_GRID
    assert len(sel.scales) == 3 and all(s > 0 for s in sel.scales)
    assert sum(r["chosen"] for r in sel.rows if r["metric"] == "mpjpe_cm") == 2
    assert sum(r["chosen"] for r in sel.rows if r["metric"] == "coverage_gap") == 1
    assert sel.aci_step in ACI_STEPS and sel.aci_early >= 0


def test_simlpe_on_a_real_bandai_trial(data_dir: Path) -> None:
    pytest.importorskip("torch")
    from nnrls.data.bandai import load_bandai_body

    full = load_bandai_body()
    train = BodySet([t for t in full if t.positions.shape[0] >= 60][:3], full.name)
    P, Y = windows(train, 10, (3, 9))
    w = train_simlpe(P, Y, (3, 9), TINY)
    test = next(t for t in full if t.meta["group"] != train[0].meta["group"])
    for pred in (SiMLPePredictor(w).fit(train), SiMLPeRLSPredictor(w, F0=1.0).fit(train)):
        res = pred.run_trial(test.positions, test.label)
        assert res.means.shape == (test.positions.shape[0] - 10 - 9 + 1, 22, 6)
        err = np.linalg.norm(res.errors[res.valid].reshape(-1, 3), axis=1)
        assert np.isfinite(err).all() and err.mean() < 0.5  # metres: a sane forecast


def test_precomputed_features_give_the_same_forecasts(rng: np.random.Generator) -> None:
    w = _weights(rng)
    train = _bodies(rng)
    pred = SiMLPeRLSPredictor(w, F0=1.0).fit(train)
    P = train[1].positions
    a = pred.run_trial(P)
    b = pred.run_trial(P, features=SiMLPePredictor(w).precompute(P))
    np.testing.assert_allclose(a.means, b.means, atol=1e-10)
    gap = P.copy()
    gap[5, 0] = np.nan
    assert SiMLPePredictor(w).precompute(gap) == {}
    # features of the wrong shape are named as features (not "phi must have shape")
    good = SiMLPePredictor(w).precompute(P)
    k = min(good)
    phi, last, ok = good[k]
    for bad, text in (({k: (phi[:1], last, ok)}, rf"features\[{k}\]: phi must have shape"),
                      ({k: (phi, last[:1], ok)}, rf"features\[{k}\]: last must have shape"),
                      ({k: (phi, last)}, rf"features\[{k}\] must be a tuple"),
                      ({"4": good[k]}, "the keys must be frame numbers"),
                      ({k: (phi, last, ok.astype(float))}, "ok must be a boolean")):  # fmt: skip
        with pytest.raises((TypeError, ValueError), match=text):
            pred.run_trial(P, features=bad)
