"""A property-based bad-input sweep (hypothesis): every refused call leaves the state
exactly as it was, every accepted call gives finite results (issue 23).

Each test id is one kind of entry point; hypothesis draws the cases (values of every
kind: huge, tiny, infinite, NaN, complex, boolean, text, wrong shapes), seeded by its
database-free profile so that a run is reproducible.
"""

from __future__ import annotations

import pickle
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nnrls._validation import MAX_MAGNITUDE
from nnrls.data import from_pandas
from nnrls.filters import RLSPAAFilter
from nnrls.filters.errors import FilterDivergenceError
from nnrls.predictors import (
    AdaptiveLinearPredictor,
    ConstantVelocityPredictor,
    KalmanPredictor,
    MixturePredictor,
    Predictor,
    SemiAdaptivePredictor,
)
from tests.predictors.test_predictors import NET, TRAIN, wiggle

SWEEP = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

#: Floats of every kind, from the ordinary to the absurd.
NUMBERS = st.one_of(
    st.floats(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e29, -1e31, 1e99, 1e200, 1e-300, 0.0, np.inf, -np.inf, np.nan]),
)
#: Values that are not a position: wrong kinds and shapes.
ODD = st.one_of(
    st.lists(NUMBERS, min_size=0, max_size=5),
    st.just("abc"),
    st.just([1j, 0, 0]),
    st.just([True, False, True]),
    st.just({"x": 1}),
    st.just(np.zeros((3, 1))),
)

PREDICTORS: dict[str, Callable[[], Predictor]] = {
    "rls": lambda: SemiAdaptivePredictor(NET, F0=10.0).fit(TRAIN),
    "rls-linear": lambda: AdaptiveLinearPredictor(F0=1.0).fit(TRAIN),
    "kalman-cv": lambda: KalmanPredictor("cv", q=1e-5, r=1e-5),
    "const-velocity": lambda: ConstantVelocityPredictor().fit(TRAIN),
    "mixture": lambda: MixturePredictor(
        [SemiAdaptivePredictor(NET, F0=10.0).fit(TRAIN), KalmanPredictor("cv", q=1e-5, r=1e-5)],
        forgetting=0.9,
    ),
}
_BUILT = {name: make() for name, make in PREDICTORS.items()}


def started(name: str) -> Predictor:
    pred: Predictor = pickle.loads(pickle.dumps(_BUILT[name]))
    pred.start(1)
    for p in wiggle(4)[:6]:
        pred.observe(p)
    return pred


def check_call(obj: Any, call: Callable[[], Any]) -> Any:
    """Run `call`: a refusal (ValueError, TypeError) must leave `obj` exactly unchanged;
    an acceptance returns its result."""
    before = pickle.dumps(obj)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return call()
    except (ValueError, TypeError, FilterDivergenceError) as exc:
        assert str(exc), "a refusal without a message"
        assert pickle.dumps(obj) == before, f"refused ({exc}) but the state changed"
        return None


def finite_forecast(pred: Predictor) -> None:
    """A forecast is finite, or refused loudly (FilterDivergenceError, beyond 1e30 m)
    with the state unchanged."""
    if pred.ready:
        out = check_call(pred, pred.forecast)
        if out is not None:
            mean, cov = out
            assert np.isfinite(mean).all() and np.isfinite(cov).all()


@pytest.mark.parametrize("name", sorted(PREDICTORS))
@SWEEP
@given(value=st.one_of(st.lists(NUMBERS, min_size=3, max_size=3), ODD))
def test_observe(name: str, value: Any) -> None:
    pred = started(name)
    if check_call(pred, lambda: pred.observe(value)) is None and _refused(pred):
        return
    finite_forecast(pred)


def _refused(pred: Predictor) -> bool:
    return len(pred.seen) == 6


@pytest.mark.parametrize("name", sorted(PREDICTORS))
@SWEEP
@given(past=st.lists(NUMBERS, min_size=9, max_size=9), target=st.lists(NUMBERS, min_size=9,
                                                                      max_size=9))  # fmt: skip
def test_adapt(name: str, past: list[float], target: list[float]) -> None:
    pred = started(name)
    if check_call(pred, lambda: done(pred.adapt, np.reshape(past, (3, 3)), target)):
        assert np.abs(past).max() <= MAX_MAGNITUDE and np.abs(target).max() <= MAX_MAGNITUDE
        finite_forecast(pred)


def done(call: Callable[..., None], *args: Any) -> bool:
    """Call it; True once it returned (a refusal raises)."""
    call(*args)
    return True


@pytest.mark.parametrize("name", sorted(PREDICTORS))
@SWEEP
@given(label=st.one_of(st.integers(-5, 5), st.text(max_size=3), st.booleans(), st.floats(),
                       st.none()))  # fmt: skip
def test_start(name: str, label: Any) -> None:
    pred = started(name)
    check_call(pred, lambda: pred.start(label))


@SWEEP
@given(z=st.one_of(st.lists(NUMBERS, min_size=2, max_size=2), ODD),
       phi=st.one_of(st.lists(NUMBERS, min_size=3, max_size=3), ODD))  # fmt: skip
def test_filter_update(z: Any, phi: Any) -> None:
    f = RLSPAAFilter(3, 2, F0=10.0, var_w=1e-3)
    for _ in range(3):
        f.step(np.array([0.1, 0.2]), np.array([0.5, -0.2, 1.0]))
    if check_call(f, lambda: done(f.step, z, phi)):
        mean, cov = f.predict_measurement(np.array([0.5, -0.2, 1.0]))
        assert np.isfinite(mean).all() and np.isfinite(cov).all()


@SWEEP
@given(phi=st.one_of(st.lists(NUMBERS, min_size=3, max_size=3), ODD))
def test_filter_forecast_is_read_only(phi: Any) -> None:
    f = RLSPAAFilter(3, 2, F0=10.0, var_w=1e-3, on_divergence="reset")
    f.step(np.array([0.1, 0.2]), np.array([0.5, -0.2, 1.0]))
    before = pickle.dumps(f)
    try:
        mean, cov = f.predict_measurement(phi)
        assert np.isfinite(mean).all() and np.isfinite(cov).all()
    except (ValueError, TypeError, FilterDivergenceError):
        pass
    assert pickle.dumps(f) == before  # a forecast never changes the filter


CELLS = st.one_of(NUMBERS, st.just(""), st.just("x"), st.just(None), st.booleans())


@SWEEP
@given(row=st.integers(0, 7), column=st.sampled_from(["trial", "frame", "x", "y", "z", "label"]),
       cell=CELLS)  # fmt: skip
def test_read_a_bad_cell(row: int, column: str, cell: Any) -> None:
    df = pd.DataFrame({"trial": ["a"] * 4 + ["b"] * 4, "frame": [0, 1, 2, 3] * 2,
                       "x": np.linspace(0, 0.1, 8), "y": 1.0, "z": 0.5,
                       "label": ["reach"] * 4 + ["wave"] * 4})  # fmt: skip
    df[column] = df[column].astype(object)
    df.loc[row, column] = cell
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ts = from_pandas(df, fps=30.0)
    except (ValueError, TypeError) as exc:
        assert str(exc)
        return
    for tr in ts:  # accepted: finite positions (NaN rows are missing frames) of sane size
        P = np.asarray(tr.positions)
        assert not np.isinf(P).any() and np.nanmax(np.abs(P), initial=0) <= MAX_MAGNITUDE
        assert tr.label_name in ("reach", "wave", "x") or isinstance(cell, (int, float))
    assert all(len(tr) <= 100 * 8 + 1000 for tr in ts)  # a gap is missing frames, bounded


@SWEEP
@given(data=st.binary(max_size=300))
def test_a_bvh_file_of_any_bytes(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    from nnrls.data import read_bvh_joints

    path = Path(tmp_path_factory.mktemp("bvh")) / "take.bvh"
    path.write_bytes(b"HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition "
                     b"Zposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n" + data)  # fmt: skip
    try:
        P, names, fps = read_bvh_joints(path)
    except ValueError as exc:
        assert "take.bvh" in str(exc)
        return
    assert np.isfinite(P).all() and fps == pytest.approx(10.0) and names == ["r"]


@SWEEP
@given(data=st.binary(max_size=200))
def test_a_model_file_of_any_bytes(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    from nnrls.predictors import load_predictor

    path = Path(tmp_path_factory.mktemp("model")) / "m.npz"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=r"m\.npz"):
        load_predictor(path)


# ------------------------------------------------------------------ every class (issue 23)
#: Examples per class and entry point (the class sweep is 14 x 3 + 6 tests).
WIDE = settings(SWEEP, max_examples=20)

#: Values of every bad kind for one cell: huge finite, NaN, inf, complex, boolean, text.
CELL = st.one_of(
    st.sampled_from([1e200, -1e200, 1e31, np.nan, np.inf, -np.inf, 1j, True, "x", None]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.complex_numbers(allow_nan=False, allow_infinity=False, min_magnitude=1e-3),
)


def _with(good: np.ndarray, at: int, cell: Any) -> Any:
    """`good` (flattened position `at`) holding `cell`, as an object array or a list."""
    out = good.astype(object)
    out.flat[at % out.size] = cell
    return out.tolist()


def _zoo(name: str) -> Any:
    from tests.predictor_zoo import BODY_ZOO, ZOO

    if name not in _ZOO_BUILT:
        _ZOO_BUILT[name] = ZOO[name][1]() if name in ZOO else BODY_ZOO[name][1]()
    return pickle.loads(pickle.dumps(_ZOO_BUILT[name]))


_ZOO_BUILT: dict[str, Any] = {}


def refused_unchanged(obj: Any, call: Callable[[], Any]) -> Any:
    """`call()`; if it is refused, the refusal has a message and `obj` is exactly as it
    was (recursively: arrays with NaN in the same places; and as its pickle)."""
    import copy

    from tests.predictor_zoo import assert_same_state

    before, raw = copy.deepcopy(obj), pickle.dumps(obj)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return call()
    except (ValueError, TypeError, FilterDivergenceError) as exc:
        # a FilterDivergenceError: a finite input so large that a filter's health check
        # refuses the step (e.g. positions of 1e8 m), a refusal too
        assert str(exc), "a refusal without a message"
        assert_same_state(before, obj, type(obj).__name__)
        assert pickle.dumps(obj) == raw, f"refused ({exc}) but the state changed"
        return _REFUSED


_REFUSED = object()


def _valid_number(cell: Any) -> bool:
    """Whether `cell` is a real number a predictor must accept (NaN, and None which numpy
    reads as NaN: a missing value)."""
    if cell is None:
        return True
    if isinstance(cell, bool) or not isinstance(cell, int | float):
        return False
    return bool(np.isnan(cell) or abs(cell) <= MAX_MAGNITUDE)


def _class_names() -> list[str]:
    from tests.predictor_zoo import ZOO

    return sorted(ZOO)


@pytest.mark.parametrize("name", _class_names())
@WIDE
@given(cell=CELL, at=st.integers(0, 2), shape=st.sampled_from([(3,), (2,), (1, 3), (4,)]))
def test_every_class_observe(name: str, cell: Any, at: int, shape: tuple[int, ...]) -> None:
    """observe: a bad cell or shape is refused with the state unchanged; an accepted one
    was valid and gives a finite forecast."""
    from tests.predictor_zoo import positions, started

    pred = started(_zoo(name))
    value = _with(np.resize(positions()[8], shape), at, cell)
    out = refused_unchanged(pred, lambda: pred.observe(value))
    if out is not _REFUSED:
        assert shape == (3,) and _valid_number(cell), f"accepted {value!r}"
        finite_forecast(pred)


@pytest.mark.parametrize("name", _class_names())
@WIDE
@given(cell=CELL, at=st.integers(0, 59))
def test_every_class_run_trial(name: str, cell: Any, at: int) -> None:
    from tests.predictor_zoo import positions, started

    pred = started(_zoo(name))
    P = _with(positions(20, seed=2), at, cell)
    out = refused_unchanged(pred, lambda: pred.run_trial(P, 1))
    if out is not _REFUSED:
        assert _valid_number(cell), f"accepted a cell {cell!r}"
        assert np.isfinite(out.means).all() and np.isfinite(out.covs).all()


@pytest.mark.parametrize("name", _class_names())
@WIDE
@given(cell=CELL, at=st.integers(0, 80), where=st.sampled_from(["past", "target"]))
def test_every_class_adapt(name: str, cell: Any, at: int, where: str) -> None:
    from tests.predictor_zoo import positions, started

    pred = started(_zoo(name))
    P = positions()
    past = P[5 : 5 + pred.n_past]
    target = P[[4 + pred.n_past + h for h in pred.leads]].ravel()
    args = {"past": past, "target": target}
    args[where] = _with(args[where], at, cell)
    out = refused_unchanged(pred, lambda: pred.adapt(args["past"], args["target"]))
    if out is not _REFUSED:
        assert _valid_number(cell) and not np.isnan(float(cell)), f"accepted {cell!r} in {where}"
        finite_forecast(pred)


def _body_names() -> list[str]:
    from tests.predictor_zoo import BODY_ZOO

    return sorted(BODY_ZOO)


@pytest.mark.parametrize("name", _body_names())
@WIDE
@given(cell=CELL, at=st.integers(0, 300))
def test_every_body_class_run_trial(name: str, cell: Any, at: int) -> None:
    from tests.predictor_zoo import BODY_ZOO, body_positions

    pred = _zoo(name)
    J = BODY_ZOO[name][2]
    pred.run_trial(body_positions(J, 20))
    P = _with(body_positions(J, 20), at, cell)
    out = refused_unchanged(pred, lambda: pred.run_trial(P))
    if out is not _REFUSED:
        assert _valid_number(cell), f"accepted a cell {cell!r}"


@SWEEP
@given(z=st.one_of(st.lists(CELL, min_size=2, max_size=2), ODD),
       h=st.one_of(st.lists(NUMBERS, min_size=4, max_size=4), ODD),
       policy=st.sampled_from(["raise", "reset"]))  # fmt: skip
def test_mekf_step(z: Any, h: Any, policy: str) -> None:
    from tests.bad_inputs_more import _mekf

    f = _mekf()
    f.on_divergence = policy
    out = refused_unchanged(f, lambda: done(f.step, z, h))
    if out is not _REFUSED:
        assert all(_valid_number(v) and not np.isnan(float(v)) for v in list(z) + list(h))
        mean, cov = f.predict_measurement(np.zeros(4))
        assert np.isfinite(mean).all() and np.isfinite(cov).all()


@SWEEP
@given(cell=CELL, at=st.integers(0, 17), which=st.sampled_from(["zs", "hs"]))
def test_mekf_batch_filter(cell: Any, at: int, which: str) -> None:
    from tests.bad_inputs_more import _mekf

    f = _mekf()
    g = np.random.default_rng(at)
    args = {"zs": g.normal(size=(3, 2)), "hs": g.normal(size=(3, 4))}
    args[which] = _with(args[which], at, cell)
    out = refused_unchanged(f, lambda: f.batch_filter(args["zs"], args["hs"]))
    if out is not _REFUSED:
        assert _valid_number(cell) and (which == "zs" or not np.isnan(float(cell)))
        assert np.isfinite(out.xs).all()


@SWEEP
@given(cell=CELL, at=st.integers(0, 11), which=st.sampled_from(["z", "phi"]))
def test_bank_step(cell: Any, at: int, which: str) -> None:
    from tests.bad_inputs_more import _bank

    b = _bank()
    args = {"z": np.zeros((3, 2)), "phi": np.linspace(0.1, 1, 12).reshape(3, 4)}
    args[which] = _with(args[which], at, cell)
    out = refused_unchanged(b, lambda: done(b.step, args["z"], args["phi"]))
    if out is not _REFUSED:
        assert _valid_number(cell) and not np.isnan(float(cell)), f"accepted {cell!r} in {which}"
