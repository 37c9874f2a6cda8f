"""Reliability of the filter: safe defaults, health checks, atomic state changes.

Short versions of the soak and stress scenarios of :mod:`tests.soak_scenarios`.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from nnrls import FilterDivergenceError
from nnrls.filters import FilterResetWarning, RLSPAAConfig, RLSPAAFilter
from tests.soak_scenarios import N_FEAT, N_OUT, World, run


@pytest.mark.parametrize(
    ("name", "steps"),
    [("soak", 20_000), ("outage", 20_000), ("still", 5_000), ("unexcited", 10_000), ("jump", 1)],
)
def test_default_filter_survives_the_stress_scenarios(name: str, steps: int) -> None:
    r = run(name, steps, seed=1, progress=False)
    assert r.finite and not r.error
    assert r.max_eig_F <= r.F0 * (1 + 1e-6)  # stabilised forgetting: F <= F0 (rounding)
    assert r.min_denominator >= 1.0
    if name != "soak":
        assert r.error_1000_later < 0.2
        assert r.steps_to_0_2 is not None and r.steps_to_0_2 <= 1000


def test_the_default_is_stabilised_forgetting_and_the_paper_is_a_preset() -> None:
    f = RLSPAAFilter(41, 9)
    assert f.anti_windup == "regularized" and f.config.on_divergence == "raise"
    assert RLSPAAConfig.paper().anti_windup is None
    assert RLSPAAConfig.authors().F0 == 1e4
    with pytest.raises(ValueError, match="bounded-trace option was removed"):
        RLSPAAFilter(4, 2, anti_windup="trace")


def wound_up(rng: np.random.Generator, **kw: Any) -> tuple[RLSPAAFilter, World]:
    """The paper's algorithm with dead units, stepped until just before it overflows."""
    w = World(3)
    f = RLSPAAFilter(N_FEAT, N_OUT, config=RLSPAAConfig.paper(lam1=0.5, msee="off", **kw))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow warnings
        for _ in range(2000):  # F0 0.5^-k overflows near k = 1014
            phi = w.features()
            z = w.target(phi)
            before = f.state_dict()
            try:
                f.step(z, phi)
            except FilterDivergenceError:
                f.load_state_dict(before)
                return f, w
            if f.n_resets:
                return f, w
    raise AssertionError("the plain filter did not diverge")


def test_divergence_raises_and_leaves_the_last_good_state(rng: np.random.Generator) -> None:
    f, w = wound_up(rng)
    before = f.state_dict()
    phi = w.features()
    with (
        pytest.raises(FilterDivergenceError, match=r"not finite|denominator|wound up") as info,
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(5):
            f.step(w.target(phi), phi)
    assert isinstance(info.value, FloatingPointError)
    after = f.state_dict()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, after[key], err_msg=key)
    assert np.isfinite(f.gain).all() and np.isfinite(f.theta).all()


def test_divergence_can_reset_and_warn(rng: np.random.Generator) -> None:
    f, w = wound_up(rng, on_divergence="reset")
    # reset at the step that failed (the measurement of that step may then be applied)
    assert f.n_resets == 1 and f.k <= 1
    assert np.abs(f.gain).max() <= np.abs(f.F0).max()
    k = f.k
    for _ in range(10):
        phi = w.features()
        with warnings.catch_warnings():
            warnings.simplefilter("error", FilterResetWarning)
            f.step(w.target(phi), phi)  # it runs on from the reset
    assert f.k == k + 10


def test_forecast_is_never_nan_with_a_finite_covariance() -> None:
    f = RLSPAAFilter(3, 2, msee="off", anti_windup=None)
    with pytest.raises(ValueError, match="theta must be finite with magnitude at most 1e"):
        f.theta = np.full((2, 3), 1e308)  # refused at the door; reached inside:
    t = f._t
    t.state = t.post = t.state._replace(theta=np.full((1, 2, 3), 1e308))
    with pytest.raises(FilterDivergenceError, match="forecast"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        f.predict_measurement(np.array([10.0, 10.0, 1.0]))


def test_constant_gain_warns_about_its_stability_limit() -> None:
    with pytest.warns(UserWarning, match=r"stable only while phi\^T F phi < 2"):
        RLSPAAFilter(3, 1, lam2=0.0)
    f = RLSPAAFilter(3, 1, lam2=0.0, F0=1.0, anti_windup=None, msee="off")
    phi = np.array([3.0, 3.0, 1.0])  # phi^T F0 phi = 19 > 2: the constant gain diverges
    with pytest.raises(FilterDivergenceError), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(2000):
            f.step(np.array([1.0]), phi)


BAD_STATES: list[tuple[dict[str, Any], str]] = [
    ({"lam1": -1.0}, "lam1 must be in"),
    ({"lam2": 5.0}, "lam2 must be in"),
    ({"msee": "fast"}, "msee must be one of"),
    ({"anti_windup": "sometimes"}, "anti_windup must be one of"),
    ({"window": 0}, "window must be an integer >= 1"),
    ({"k": 2.5}, r"state\['k'\] must be an integer"),
    ({"n_changes": 99}, r"state\['n_changes'\] must be in"),
    ({"gain": -np.eye(5)[None]}, "positive"),
    ({"W": -np.eye(3)[None]}, "positive semi-definite"),
    ({"F0": np.zeros((5, 5))}, "positive definite"),
    ({"theta": np.full((1, 3, 5), np.nan)}, "must be finite"),
    ({"gain_kind": "covariance"}, "gain_kind"),
    ({"msee": "dense"}, "msee"),
    ({"N": None}, "missing the keys"),
    ({"format": "nnrls-rlspaa-9"}, "format"),
]


@pytest.mark.parametrize(("change", "message"), BAD_STATES)
def test_load_state_dict_validates_everything_first(
    rng: np.random.Generator, change: dict[str, Any], message: str
) -> None:
    f = RLSPAAFilter(5, 3, lam1=0.97, var_w=0.05)
    for _ in range(5):
        f.step(rng.normal(size=3), np.append(rng.normal(size=4), 1.0))
    before = f.state_dict()
    with pytest.raises(ValueError, match=message):
        f.load_state_dict({**before, **change})
    after = f.state_dict()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, after[key], err_msg=key)
        else:
            assert value == after[key], key


def test_batch_filter_is_all_or_nothing(rng: np.random.Generator) -> None:
    f = RLSPAAFilter(4, 2)
    phis = np.column_stack([rng.normal(size=(20, 3)), np.ones(20)])
    zs = rng.normal(size=(20, 2))
    phis[13, 1] = np.nan
    before = f.state_dict()
    with pytest.raises(ValueError, match="row 13: phi must be finite"):
        f.batch_filter(zs, phis)
    assert f.k == 0
    np.testing.assert_array_equal(f.state_dict()["theta"], before["theta"])
    # a step refused by the health check rolls the whole batch back
    g, w = wound_up(rng)
    k = g.k
    phis2 = np.array([w.features() for _ in range(5)])
    with pytest.raises(FilterDivergenceError), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        g.batch_filter([w.target(p) for p in phis2], phis2)
    assert g.k == k
