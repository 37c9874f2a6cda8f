"""filterpy users' habits on the RLS-PAA filter: each works as in filterpy or fails clearly."""

from __future__ import annotations

import copy
import pickle
from typing import Any

import numpy as np
import pytest
from filterpy.common import Saver

from nnrls.filters import LinearRLSPAAFilter, RLSPAABank, RLSPAAConfig, RLSPAAFilter
from nnrls.filters import rls_paa_step as step


def stepped(rng: np.random.Generator, T: int = 10) -> RLSPAAFilter:
    f = RLSPAAFilter(5, 3, lam1=0.97, var_w=0.05, window=4)
    for _ in range(T):
        phi = np.append(rng.normal(size=4), 1.0)
        f.step(rng.normal(size=3), phi)
    return f


def test_in_place_writes_into_the_state_fail_clearly(rng: np.random.Generator) -> None:
    f = stepped(rng)
    before = f.state_dict()
    cases: list[tuple[str, Any]] = [
        ("P", (0, 0)),
        ("gain", (0, 0)),
        ("x", 0),
        ("theta", (0, 0)),
        ("W", (1, 1)),
    ]
    for attr, index in cases:
        with pytest.raises(ValueError, match=f"{attr} is a read-only view.*f.{attr} = new"):
            getattr(f, attr)[index] = -7.0
    with pytest.raises(ValueError, match="read-only view"):
        np.add(f.gain, 1.0, out=f.gain)
    after = f.state_dict()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, after[key])


def test_augmented_assignment_goes_through_the_validated_setter(
    rng: np.random.Generator,
) -> None:
    f = stepped(rng)
    F = np.array(f.gain)
    f.gain *= 2
    np.testing.assert_allclose(f.gain, 2 * F, rtol=1e-12)
    with pytest.raises(ValueError, match="gain must be positive definite"):
        f.gain *= -1
    f.x += 1.0
    with pytest.raises(ValueError, match="x must be finite"):
        f.x *= np.nan
    with pytest.raises(ValueError, match="lam1 must be in"):
        f.lam1 = -5
    # P is W kron N, computed: it cannot be assigned (LinearRLSPAAFilter's can be given)
    with pytest.raises(AttributeError, match="P is read-only"):
        f.P *= 10  # type: ignore[misc]


def test_derived_arrays_are_ordinary_writable_arrays(rng: np.random.Generator) -> None:
    f = stepped(rng)
    for derived in (
        f.gain + 1,
        f.gain.copy(),
        np.zeros_like(f.gain),
        np.linalg.inv(f.gain),
        f.gain @ f.gain,
    ):
        assert type(derived) is np.ndarray
        derived[0, 0] = 1.0  # no error
    assert type(f.gain.sum()) is np.float64


def test_filterpy_names(rng: np.random.Generator) -> None:
    f = stepped(rng)
    assert (f.dim_x, f.dim_z) == (15, 3)
    f.R = 0.2
    np.testing.assert_array_equal(f.W, 0.2 * np.eye(3))
    np.testing.assert_array_equal(f.R, f.W)
    phi = np.append(rng.normal(size=4), 1.0)
    f.predict()
    np.testing.assert_array_equal(f.x_prior, f.x)
    P_prior, x_prior = np.array(f.P_prior), np.array(f.x_prior)
    f.update(rng.normal(size=3), phi)
    np.testing.assert_array_equal(f.x_post, f.x)
    np.testing.assert_array_equal(f.P_post, f.P)
    assert not np.array_equal(P_prior, f.P_post)
    np.testing.assert_array_equal(f.x.reshape(3, 5), f.theta)
    # filterpy's meanings: x_post = x_prior + K y; P is the covariance, X_theta = P + E E^T
    np.testing.assert_allclose(f.x_post, x_prior + f.K @ f.y, rtol=1e-12, atol=1e-14)
    E = np.asarray(f.E).ravel()
    np.testing.assert_allclose(f.X_theta, f.P + np.outer(E, E), rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(f.P, np.kron(f.W, f.N), rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("name", ["Q", "H", "B", "u", "alpha", "nonsense"])
def test_unknown_attributes_cannot_be_set(rng: np.random.Generator, name: str) -> None:
    f = stepped(rng)
    with pytest.raises(AttributeError, match=r"the attributes that can be set are \[.*'gain'"):
        setattr(f, name, np.eye(4))


def test_f_is_not_the_gain_and_says_where_it_is(rng: np.random.Generator) -> None:
    f = stepped(rng)
    with pytest.raises(AttributeError, match=r"state transition.*f\.gain"):
        _ = f.F
    with pytest.raises(AttributeError, match="can be set are"):
        f.F = np.eye(5)


def test_update_takes_filterpy_call_shapes(rng: np.random.Generator) -> None:
    f, g = stepped(rng), stepped(np.random.default_rng(99))
    g.load_state_dict(f.state_dict())
    z, phi = rng.normal(size=3), np.append(rng.normal(size=4), 1.0)
    f.update(z, phi, R=0.1)  # filterpy's update(z, R): here by keyword, and c W only
    g.update(z, phi=phi, R=2 * np.array(g.W))
    np.testing.assert_array_equal(f.theta, g.theta)  # the gain does not depend on R
    np.testing.assert_allclose(f.S, g.S)
    with pytest.raises(TypeError, match=r"phi \(the second argument\).*R="):
        f.update(z, 1e-4)
    with pytest.raises(TypeError):
        f.update(z, phi, 1e-4)
    with pytest.raises(ValueError, match="R must be a multiple c W"):
        f.update(z, phi, R=np.diag([1.0, 2.0, 3.0]))


def test_filterpy_saver_and_a_loop_as_filterpy_docs_write_it(rng: np.random.Generator) -> None:
    # as in filterpy's documentation: predict, update, save; z=None is a missing one
    f = RLSPAAFilter(5, 3, lam1=0.97, var_w=0.05, window=4)
    s = Saver(f)
    zs: list[np.ndarray | None] = [rng.normal(size=3) for _ in range(12)]
    zs[4] = None
    phis = [np.append(rng.normal(size=4), 1.0) for _ in range(12)]
    for z, phi in zip(zs, phis, strict=True):
        f.predict()
        f.update(z, phi)
        s.save()
    s.to_array()
    assert s.x.shape == (12, 15) and s.P.shape == (12, 15, 15)
    assert s.P_prior.shape == s.P_post.shape == (12, 15, 15)
    assert s.theta.shape == (12, 3, 5) and s.gain.shape == (12, 5, 5)
    assert np.isnan(s.y[4]).all() and np.isnan(s.z[4]).all() and np.isnan(s.log_likelihood[4])
    np.testing.assert_array_equal(s.x[4], s.x[3])  # nothing adapted without a measurement
    np.testing.assert_array_equal(s.P[-1], f.P)
    np.testing.assert_array_equal(s.x_prior[-1], s.x[-2])
    for heavy in ("_t", "_c", "_prior_state"):
        assert heavy not in s.keys


def test_batch_filter_unpacks_as_filterpy(rng: np.random.Generator) -> None:
    f = stepped(rng)
    g = pickle.loads(pickle.dumps(f))
    zs = rng.normal(size=(6, 3))
    phis = np.column_stack([rng.normal(size=(6, 4)), np.ones(6)])
    means, covariances, means_p, covariances_p = f.batch_filter(zs, phis)
    for i in range(6):
        g.predict()
        np.testing.assert_array_equal(means_p[i], g.x)
        np.testing.assert_array_equal(covariances_p[i], g.P)
        g.update(zs[i], phis[i])
        np.testing.assert_array_equal(means[i], g.x)
        np.testing.assert_array_equal(covariances[i], g.P)


def test_deepcopy_and_pickle_continue_identically(rng: np.random.Generator) -> None:
    f = stepped(rng)
    g, h = copy.deepcopy(f), pickle.loads(pickle.dumps(f))
    phi = np.append(rng.normal(size=4), 1.0)
    z = rng.normal(size=3)
    for x in (f, g, h):
        x.step(z, phi)
    np.testing.assert_array_equal(f.theta, g.theta)
    np.testing.assert_array_equal(f.P, h.P)


def test_pure_step_functions_equal_the_class(rng: np.random.Generator) -> None:
    f = RLSPAAFilter(5, 3, lam1=0.97, var_w=0.05, window=4)
    state, c, W = f._t.state, f._c, f._W
    for _ in range(30):
        phi = np.append(rng.normal(size=4), 1.0)
        z = rng.normal(size=3)
        f.step(z, phi)
        state = step.predict(state, c)
        state, out = step.update(state, c, z[None], phi[None], W, W)
        np.testing.assert_array_equal(out.innovation[0], f.y)
    np.testing.assert_array_equal(state.theta[0], f.theta)
    np.testing.assert_array_equal(np.linalg.inv(state.gain[0]), np.linalg.inv(f._t.state.gain[0]))
    assert state.N is not None
    np.testing.assert_array_equal(state.N[0], f.N)


def test_the_bank_and_the_linear_filter_speak_filterpy_too(rng: np.random.Generator) -> None:
    bank = RLSPAABank(2, 5, 3, var_w=0.05)
    lin = LinearRLSPAAFilter(6, 2, var_w=0.05)
    for obj, z, h in (
        (bank, np.zeros((2, 3)), np.ones((2, 5))),
        (lin, np.zeros(2), np.ones((2, 6))),
    ):
        s = Saver(obj)
        for _ in range(3):
            obj.predict()
            obj.update(z, h)
            s.save()
            obj.predict()
            obj.update(None, h)
            s.save()
        s.to_array()
        assert s.x.shape[0] == 6 and s.P.shape[0] == 6
        with pytest.raises(AttributeError, match="can be set are"):
            obj.Q = 1.0


def test_options_are_one_config() -> None:
    cfg = RLSPAAConfig(lam1=0.99, F0=10.0)
    f = RLSPAAFilter(4, 2, config=cfg, window=3)
    assert (f.lam1, f.window, f.config.F0) == (0.99, 3, 10.0)
    with pytest.raises(TypeError, match="unknown RLS-PAA options"):
        RLSPAAFilter(4, 2, lamda=0.9)
    with pytest.raises(TypeError, match="drift must be True or False"):
        RLSPAAConfig(drift="False")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="F0 must be real"):
        RLSPAAConfig(F0=np.array([1 + 1j, 1]))


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_the_prior_of_a_step_keeps_the_settings_it_ran_with(backend: str) -> None:
    """After a fused step the prior is made when read: a change of lam1 afterwards must
    not change it (the review of the fused time update found it did)."""
    g = np.random.default_rng(0)
    data = [(g.normal(size=2), g.normal(size=3)) for _ in range(5)]
    a, b = (RLSPAAFilter(3, 2, lam1=0.99, backend=backend) for _ in range(2))
    for f in (a, b):
        for z, phi in data:
            f.step(z, phi)
    want = a.gain_prior.copy(), a.P_prior.copy()
    b.lam1 = 0.5
    np.testing.assert_array_equal(b.gain_prior, want[0])
    np.testing.assert_array_equal(b.P_prior, want[1])
