"""Contracts of the RLS-PAA filter objects: filterpy interop, persistence, validation."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest
from filterpy.common import Saver
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

from nnrls.filters import LinearRLSPAAFilter, RLSPAAFilter
from nnrls.gaussian import confidence_ellipsoid, log_pdf


def make(
    rng: np.random.Generator, n: int = 4, m: int = 3, T: int = 40, **kw: Any
) -> tuple[RLSPAAFilter, np.ndarray, np.ndarray]:
    phis = np.column_stack([rng.normal(size=(T, n - 1)), np.ones(T)])
    zs = rng.normal(size=(T, m))
    return RLSPAAFilter(n, m, lam1=0.97, var_w=0.05, window=4, **kw), zs, phis


def assert_same_state(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


def test_saver_records_every_step(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    saver = Saver(f)
    for z, phi in zip(zs, phis, strict=True):
        f.step(z, phi)
        saver.save()
    saver.to_array()
    assert saver.theta.shape == (len(zs), 3, 4)
    assert saver.gain.shape == (len(zs), 4, 4)
    assert saver.log_likelihood.shape == (len(zs),)
    np.testing.assert_array_equal(saver.theta[-1], f.theta)


@pytest.mark.parametrize("msee", ["structured", "off"])
def test_state_dict_round_trip_continues_bit_identically(
    rng: np.random.Generator, msee: str
) -> None:
    f, zs, phis = make(rng, msee=msee)
    for z, phi in zip(zs[:20], phis[:20], strict=True):
        f.step(z, phi)
    g = RLSPAAFilter(4, 3)  # default configuration: everything comes from the state
    g.load_state_dict(f.state_dict())
    for z, phi in zip(zs[20:], phis[20:], strict=True):
        f.step(z, phi)
        g.step(z, phi)
    assert_same_state(f.state_dict(), g.state_dict())


def test_pickle_round_trip_continues_bit_identically(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng, anti_windup="regularized")
    for z, phi in zip(zs[:20], phis[:20], strict=True):
        f.step(z, phi)
    g = pickle.loads(pickle.dumps(f))
    for z, phi in zip(zs[20:], phis[20:], strict=True):
        f.step(z, phi)
        g.step(z, phi)
    assert_same_state(f.state_dict(), g.state_dict())
    assert f.log_likelihood == g.log_likelihood


def test_batch_filter_equals_loop_and_is_frozen(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    g = pickle.loads(pickle.dumps(f))
    zlist: list[np.ndarray | None] = list(zs)
    zlist[5] = None
    res = f.batch_filter(zlist, phis, store_gain=True)
    for i, (z, phi) in enumerate(zip(zlist, phis, strict=True)):
        g.predict()
        mean, cov = g.predict_measurement(phi)
        g.update(z, phi)
        np.testing.assert_array_equal(res.forecasts[i], mean)
        np.testing.assert_array_equal(res.forecast_covariances[i], cov)
        np.testing.assert_array_equal(res.thetas[i], g.theta)
        assert res.gains is not None
        np.testing.assert_array_equal(res.gains[i], g.gain)
        if z is None:
            assert np.all(np.isnan(res.innovations[i]))
        else:
            assert res.log_likelihoods[i] == g.log_likelihood
    with pytest.raises(ValueError):
        res.forecasts[0, 0] = 1.0
    with pytest.raises(AttributeError):
        res.forecasts = res.forecasts  # type: ignore[misc]


def test_lazy_likelihood_matches_scipy(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    for z, phi in zip(zs[:10], phis[:10], strict=True):
        f.predict()
        mean, cov = f.predict_measurement(phi)
        f.update(z, phi)
        assert f.y is not None and f.S is not None
        np.testing.assert_allclose(f.y, z - mean)
        np.testing.assert_allclose(f.S, cov)
        expected = multivariate_normal(mean, cov).logpdf(z)
        assert f.log_likelihood == pytest.approx(expected, rel=1e-10)
        assert f.likelihood == pytest.approx(np.exp(expected), rel=1e-10)
        assert f.mahalanobis == pytest.approx(np.sqrt((z - mean) @ np.linalg.solve(cov, z - mean)))


def test_predict_measurement_changes_nothing(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    for z, phi in zip(zs[:5], phis[:5], strict=True):
        f.step(z, phi)
    before = f.state_dict()
    phi = phis[6].copy()
    f.predict_measurement(phi)
    assert_same_state(before, f.state_dict())
    np.testing.assert_array_equal(phi, phis[6])


def test_inputs_are_left_unchanged(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    z0, p0 = zs.copy(), phis.copy()
    f.batch_filter(zs, phis)
    np.testing.assert_array_equal(zs, z0)
    np.testing.assert_array_equal(phis, p0)


BAD_CALLS: list[tuple[str, dict[str, Any], str]] = [
    ("z", {"z": np.ones(2)}, "z must have shape (3,)"),
    ("z", {"z": np.array([1.0, np.nan, 0.0])}, "z must be finite"),
    ("phi", {"phi": np.ones(5)}, "phi must have shape (4,)"),
    ("phi", {"phi": np.array([1.0, np.inf, 0.0, 1.0])}, "phi must be finite"),
    ("R", {"R": -1.0}, "R must be positive semi-definite"),
    ("R", {"R": np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])}, "R must be symmetric"),
    ("R", {"R": np.ones((2, 2))}, "R must be a scalar, a (3,) vector"),
    ("R", {"R": np.diag([1.0, 2.0, 3.0])}, "R must be a multiple c W"),
]


@pytest.mark.parametrize(("arg", "kwargs", "message"), BAD_CALLS)
@pytest.mark.parametrize("method", ["update", "step"])
def test_bad_input_raises_and_leaves_state_unchanged(
    rng: np.random.Generator, arg: str, kwargs: dict[str, Any], message: str, method: str
) -> None:
    f, zs, phis = make(rng)
    for z, phi in zip(zs[:5], phis[:5], strict=True):
        f.step(z, phi)
    call = {"z": zs[5], "phi": phis[5], **kwargs}
    before = f.state_dict()
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        getattr(f, method)(**call)
    assert_same_state(before, f.state_dict())


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"lam1": 0.0}, r"lam1 must be in \(0, 1\]"),
        ({"lam1": 1.01}, r"lam1 must be in \(0, 1\]"),
        ({"lam2": -0.1}, r"lam2 must be in \[0, 2\]"),
        ({"lam2": 2.5}, r"lam2 must be in \[0, 2\]"),
        ({"F0": -1.0}, r"F0 must be in \[1e-30, 1e\+30\]"),
        ({"var_w": [1.0, 1.0]}, "var_w must be a scalar"),
        ({"theta": np.zeros((4, 3))}, r"theta must have shape \(3, 4\)"),
        ({"window": 0}, "window must be an integer >= 1"),
        ({"msee": "fast"}, "msee must be one of"),
        ({"anti_windup": "yes"}, "anti_windup must be one of"),
    ],
)
def test_bad_configuration_raises(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RLSPAAFilter(4, 3, **kwargs)


def test_wrong_types_raise_type_error() -> None:
    with pytest.raises(TypeError, match="n_features must be an integer"):
        RLSPAAFilter(4.0, 3)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="lam1 must be a real number"):
        RLSPAAFilter(4, 3, lam1="0.9")
    f = RLSPAAFilter(4, 3)
    with pytest.raises(TypeError, match="phi must be a numeric array"):
        f.update(np.zeros(3), {"a": 1})
    with pytest.raises(TypeError, match=r"X_theta0 .* is LinearRLSPAAFilter's"):
        RLSPAAFilter(4, 3, X_theta0=np.eye(12))


def test_repr_names_the_state() -> None:
    text = repr(RLSPAAFilter(4, 3))
    assert text.startswith("RLSPAAFilter object")
    for name in ("lam1 = 0.998", "theta = ", "gain = ", "log-likelihood"):
        assert name in text


def test_filterpy_aliases(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    f.step(zs[0], phis[0])
    np.testing.assert_array_equal(f.x, f.theta.ravel())
    P, X = f.P, f.X_theta
    assert P is not None and X is not None
    E = np.asarray(f.E).ravel()
    np.testing.assert_allclose(X, P + np.outer(E, E), rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(f.theta_post, f.theta)
    np.testing.assert_allclose(
        f.gain_prior,
        f.gain_post + np.outer(f.gain_prior @ phis[0], f.gain_vector),
        rtol=1e-12,
        atol=1e-9,
    )
    np.testing.assert_array_equal(f.K, np.kron(np.eye(3), f.gain_vector[:, None]))


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(1, 6),
    m=st.integers(1, 4),
    T=st.integers(1, 30),
    lam1=st.floats(0.5, 1.0),
    lam2=st.floats(0.0, 2.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_structured_equals_dense_and_batch_equals_loop(
    n: int, m: int, T: int, lam1: float, lam2: float, seed: int
) -> None:
    g = np.random.default_rng(seed)
    phis = g.normal(size=(T, n))
    zs = g.normal(size=(T, m))
    fast = RLSPAAFilter(n, m, lam1=lam1, lam2=lam2, F0=10.0, var_w=0.1, window=3)
    dense = LinearRLSPAAFilter(
        n * m, m, lam1=lam1, lam2=lam2, F0=10.0, var_w=0.1, window=3, msee="dense"
    )
    loop = pickle.loads(pickle.dumps(fast))
    res = fast.batch_filter(zs, phis)
    dense_res = dense.batch_filter(zs, [np.kron(np.eye(m), phi[None, :]) for phi in phis])
    for z, phi in zip(zs, phis, strict=True):
        loop.step(z, phi)
    np.testing.assert_array_equal(res.thetas[-1], loop.theta)
    assert res.thetas.shape == (T, m, n) and res.forecast_covariances.shape == (T, m, m)
    scale = max(1.0, float(np.abs(dense_res.forecast_covariances).max()))
    np.testing.assert_allclose(
        res.forecast_covariances, dense_res.forecast_covariances, rtol=1e-6, atol=1e-9 * scale
    )
    Xf, Xd = fast.X_theta, dense.X_theta
    assert Xf is not None and Xd is not None
    np.testing.assert_allclose(Xf, Xd, rtol=1e-6, atol=1e-9 * max(1.0, float(np.abs(Xd).max())))
    assert np.linalg.eigvalsh(fast.gain)[0] > 0


def test_linear_filter_validates_h() -> None:
    f = LinearRLSPAAFilter(6, 2)
    with pytest.raises(ValueError, match=r"H must have shape \(2, 6\)"):
        f.update(np.zeros(2), np.zeros((6, 2)))


def test_ellipsoid_of_a_horizon_block() -> None:
    mean = np.arange(9.0)
    cov = np.diag([1.0, 4.0, 9.0, 1, 1, 1, 1, 1, 1])
    e = confidence_ellipsoid(mean, cov, horizon=1, level=0.95)
    np.testing.assert_allclose(e.semi_axes, np.sqrt(7.814727903251178 * np.array([1, 4, 9])))
    assert e.contains(mean[:3] + [0, 0, 8.0]) and not e.contains(mean[:3] + [0, 0, 8.5])
    assert e.volume == pytest.approx(4 / 3 * np.pi * np.prod(e.semi_axes))
    with pytest.raises(ValueError, match=r"horizon must be in 1\.\.3"):
        confidence_ellipsoid(mean, cov, horizon=4)


def test_gaussian_logpdf_handles_singular_covariance() -> None:
    S = np.diag([1.0, 0.0])
    assert log_pdf(np.array([0.5, 0.0]), S) == pytest.approx(
        multivariate_normal(np.zeros(1), 1.0).logpdf(0.5)
    )
    assert log_pdf(np.array([0.5, 1.0]), S) == float("-inf")


def test_bad_state_dict_raises_and_changes_nothing(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    for z, phi in zip(zs[:5], phis[:5], strict=True):
        f.step(z, phi)
    before = f.state_dict()
    bad = dict(before, gain=np.eye(3))
    with pytest.raises(ValueError, match=r"state\['gain'\] must have shape \(1, 4, 4\)"):
        f.load_state_dict(bad)
    with pytest.raises(ValueError, match="state is missing the keys"):
        f.load_state_dict({"theta": before["theta"]})
    assert_same_state(before, f.state_dict())


def previous_format(f: RLSPAAFilter, kind: str | None = "factored") -> dict[str, Any]:
    """The state of `f` as the previous version (format nnrls-rlspaa-3) saved it."""
    d = f.state_dict()
    old = {k: d[k] for k in ("lam1", "lam2", "window", "msee", "drift", "anti_windup",
                             "on_divergence", "gain_kind", "F0")}  # fmt: skip
    old.update(
        format="nnrls-rlspaa-3",
        theta=d["theta"][0],
        theta0=d["theta0"][0],
        gain=d["gain"][0],
        W=d["W"][0],
        E=np.zeros(f.dim_x) if d["E"] is None else d["E"][0].ravel(),
        n_changes=int(d["n_changes"][0]),
        change_pos=int(d["change_pos"][0]),
        k=int(d["k"][0]),
        msee_kind=kind,
        N=None if d["N"] is None else d["N"][0],
        P=None,
        X=None,
        W_factor=None if d["N"] is None else d["W"][0],
    )
    if d["changes_innov"] is not None:
        old["changes_innov"], old["changes_gain"] = d["changes_innov"][0], d["changes_gain"][0]
    return old


@pytest.mark.parametrize("msee", ["structured", "off"])
def test_previous_state_format_is_migrated(rng: np.random.Generator, msee: str) -> None:
    f, zs, phis = make(rng, msee=msee)
    for z, phi in zip(zs[:20], phis[:20], strict=True):
        f.step(z, phi)
    g = RLSPAAFilter(4, 3)
    g.load_state_dict(previous_format(f, "factored" if msee == "structured" else None))
    for z, phi in zip(zs[20:], phis[20:], strict=True):
        f.step(z, phi)
        g.step(z, phi)
    assert_same_state(f.state_dict(), g.state_dict())


def test_previous_dense_state_is_refused_saying_how_to_resave(rng: np.random.Generator) -> None:
    f, zs, phis = make(rng)
    f.step(zs[0], phis[0])
    before = f.state_dict()
    old = previous_format(f, "central")
    with pytest.raises(ValueError, match=r"nnrls-rlspaa-3.*re-save"):
        f.load_state_dict(old)
    assert_same_state(before, f.state_dict())


@pytest.mark.parametrize("msee", ["structured", "dense", "off"])
def test_linear_state_dict_round_trip(rng: np.random.Generator, msee: str) -> None:
    f = LinearRLSPAAFilter(6, 2, lam1=0.97, var_w=0.05, window=3, msee=msee)
    Hs = rng.normal(size=(30, 2, 6))
    zs = rng.normal(size=(30, 2))
    for z, H in zip(zs[:15], Hs[:15], strict=True):
        f.step(z, H)
    g = LinearRLSPAAFilter(6, 2)
    g.load_state_dict(f.state_dict())
    for z, H in zip(zs[15:], Hs[15:], strict=True):
        f.step(z, H)
        g.step(z, H)
    assert_same_state(f.state_dict(), g.state_dict())
