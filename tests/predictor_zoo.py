"""One small fitted instance of every predictor class, and an exact state comparison.

:data:`ZOO` (one-joint predictors) and :data:`BODY_ZOO` (whole-body predictors) hold a
factory for every concrete class of :class:`~nnrls.predictors.Predictor` and
:class:`~nnrls.predictors.body.BodyPredictor` (:func:`concrete_classes` finds them, as
river's contract tests iterate over every estimator; a new class without a factory
fails ``test_the_zoo_holds_every_predictor_class``). :func:`assert_same_state` compares
two objects attribute by attribute, recursively (arrays with ``np.array_equal``, NaN in
the same places), so that a refused call can be checked to change nothing.
"""

from __future__ import annotations

import copy
import dataclasses
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from nnrls.predictors import (
    AdaptiveLinearPredictor,
    AggregatePredictor,
    ConformalPredictor,
    ConstantVelocityPredictor,
    IdentifierPredictor,
    KalmanPredictor,
    MEKFPredictor,
    MixturePredictor,
    OnlineGradientPredictor,
    ParticlePredictor,
    Predictor,
    SemiAdaptivePredictor,
    StaticNetworkPredictor,
    ZeroVelocityPredictor,
)
from nnrls.predictors.body import BodyPredictor, BodyRLSPredictor
from nnrls.predictors.body_conformal import BodyConformalPredictor
from nnrls.predictors.body_kinematic import BodyConstantVelocity, BodyKalmanCV, BodyZeroVelocity
from tests.predictors.test_predictors import NET, TRAIN, wiggle

__all__ = [
    "BODY_ZOO",
    "ZOO",
    "assert_same_state",
    "body_positions",
    "concrete_classes",
    "positions",
    "started",
]


def _rls() -> SemiAdaptivePredictor:
    return SemiAdaptivePredictor(NET, F0=10.0).fit(TRAIN)


def _kalman() -> KalmanPredictor:
    return KalmanPredictor("cv", q=1e-5, r=1e-5)


#: name -> (class, factory) of every one-joint predictor class (some in two set-ups).
ZOO: dict[str, tuple[type, Callable[[], Predictor]]] = {
    "rls": (SemiAdaptivePredictor, _rls),
    "rls-per-horizon": (
        SemiAdaptivePredictor,
        lambda: SemiAdaptivePredictor(NET, mode="per_horizon", F0=10.0).fit(TRAIN),
    ),
    "rls-linear": (AdaptiveLinearPredictor, lambda: AdaptiveLinearPredictor(F0=1.0).fit(TRAIN)),
    "nn-static": (StaticNetworkPredictor, lambda: StaticNetworkPredictor(NET).fit(TRAIN)),
    "const-velocity": (ConstantVelocityPredictor, lambda: ConstantVelocityPredictor().fit(TRAIN)),
    "zero-velocity": (ZeroVelocityPredictor, lambda: ZeroVelocityPredictor().fit(TRAIN)),
    "kalman-cv": (KalmanPredictor, _kalman),
    "particle-cv": (
        ParticlePredictor,
        lambda: ParticlePredictor(n_particles=50, q=1e-5, r=1e-5, seed=3),
    ),
    "identifier": (IdentifierPredictor, lambda: IdentifierPredictor(NET).fit(TRAIN)),
    "mekf": (MEKFPredictor, lambda: MEKFPredictor(NET, adapt=2, gain=0.5).fit(TRAIN)),
    "sgd": (OnlineGradientPredictor, lambda: OnlineGradientPredictor(NET, lr=0.05).fit(TRAIN)),
    "mixture": (MixturePredictor, lambda: MixturePredictor([_rls(), _kalman()], forgetting=0.9)),
    "aggregate": (
        AggregatePredictor,
        lambda: AggregatePredictor([_rls(), _kalman()], record_weights=True),
    ),
    "conformal": (
        ConformalPredictor,
        lambda: ConformalPredictor(AggregatePredictor([_rls(), _kalman()]), gamma=0.05),
    ),
}


def _simlpe() -> BodyPredictor:
    from nnrls.predictors.simlpe import SiMLPePredictor
    from tests.predictors.test_simlpe import _bodies, _weights  # needs torch

    return SiMLPePredictor(_weights(np.random.default_rng(0))).fit(
        _bodies(np.random.default_rng(1))
    )


def _simlpe_rls() -> BodyPredictor:
    from nnrls.predictors.simlpe import SiMLPeRLSPredictor
    from tests.predictors.test_simlpe import _bodies, _weights

    return SiMLPeRLSPredictor(_weights(np.random.default_rng(0)), reset="keep").fit(
        _bodies(np.random.default_rng(1))
    )


def _body_rls() -> BodyPredictor:
    return BodyRLSPredictor(NET, F0=1.0, var_w=np.eye(9) * 1e-4, reset="keep")


#: name -> (class, factory, joints) of every whole-body predictor class.
BODY_ZOO: dict[str, tuple[str, Callable[[], BodyPredictor], int]] = {
    "body-const-velocity": (
        "BodyConstantVelocity",
        lambda: BodyConstantVelocity(cov=np.eye(9) * 1e-4),
        2,
    ),
    "body-zero-velocity": ("BodyZeroVelocity", lambda: BodyZeroVelocity(cov=np.eye(9) * 1e-4), 2),
    "body-kalman-cv": ("BodyKalmanCV", lambda: BodyKalmanCV(), 2),
    "body-rls-keep": ("BodyRLSPredictor", _body_rls, 2),
    "simlpe": ("SiMLPePredictor", _simlpe, 3),
    "simlpe-rls-keep": ("SiMLPeRLSPredictor", _simlpe_rls, 3),
    "body-rls-aci": (
        "BodyConformalPredictor",
        lambda: BodyConformalPredictor(_body_rls(), gamma=0.05),
        2,
    ),
}


def concrete_classes(base: type) -> set[type]:
    """Every concrete (non-abstract, public) subclass of `base`, at any depth."""
    out: set[type] = set()
    todo: list[type] = list(base.__subclasses__())
    while todo:
        cls = todo.pop()
        todo += cls.__subclasses__()
        public = not cls.__name__.startswith("_") and cls.__module__.startswith("nnrls.")
        if public and not getattr(cls, "__abstractmethods__", None):
            out.add(cls)
    return out


def positions(T: int = 30, seed: int = 4) -> np.ndarray:
    """A short trial of one joint."""
    return wiggle(seed, T)


def body_positions(J: int, T: int = 30) -> np.ndarray:
    """A short whole-body trial of J joints."""
    return np.stack([wiggle(s, T) for s in range(J)], axis=1)


def started(pred: Predictor, frames: int = 8) -> Predictor:
    """`pred` started on label 1 with `frames` positions observed."""
    pred.start(1)
    for p in positions()[:frames]:
        pred.observe(p)
    return pred


def assert_same_state(before: Any, after: Any, path: str = "obj") -> None:
    """Raise AssertionError naming the first attribute where `after` differs from
    `before` (a deep copy taken before the call)."""
    _compare(before, after, path, {})


def _compare(a: Any, b: Any, path: str, seen: dict[int, int]) -> None:
    if id(a) in seen and seen[id(a)] == id(b):
        return
    if type(a) is not type(b):
        raise AssertionError(f"{path}: {type(a).__name__} became {type(b).__name__}")
    if isinstance(a, np.ndarray):
        same = a.shape == b.shape and a.dtype == b.dtype
        if same and a.dtype.kind in "fc":
            same = np.array_equal(a, b, equal_nan=True)
        elif same:
            same = np.array_equal(a, b)
        if not same:
            raise AssertionError(f"{path}: the array changed")
        return
    if isinstance(a, float) and np.isnan(a) and np.isnan(b):
        return
    if isinstance(a, bool | int | float | complex | str | bytes | type(None) | np.generic):
        if a != b:
            raise AssertionError(f"{path}: {a!r} became {b!r}")
        return
    if isinstance(a, np.random.Generator):
        if a.bit_generator.state != b.bit_generator.state:
            raise AssertionError(f"{path}: the random generator moved")
        return
    seen[id(a)] = id(b)
    if isinstance(a, list | tuple | deque):
        if len(a) != len(b):
            raise AssertionError(f"{path}: length {len(a)} became {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _compare(x, y, f"{path}[{i}]", seen)
        return
    if isinstance(a, dict):
        if list(a) != list(b):
            raise AssertionError(f"{path}: keys {list(a)} became {list(b)}")
        for k in a:
            _compare(a[k], b[k], f"{path}[{k!r}]", seen)
        return
    if callable(a) and not hasattr(a, "__dict__"):
        return
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        for f in dataclasses.fields(a):
            _compare(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}", seen)
        return
    attrs_a = dict(getattr(a, "__dict__", {}))
    attrs_b = dict(getattr(b, "__dict__", {}))
    for c in type(a).__mro__:
        for n in getattr(c, "__slots__", ()):
            if n not in ("__dict__", "__weakref__") and hasattr(a, n):
                attrs_a[n] = getattr(a, n)
                attrs_b[n] = getattr(b, n, _MISSING)
    if list(attrs_a) != list(attrs_b):
        raise AssertionError(f"{path}: attributes {list(attrs_a)} became {list(attrs_b)}")
    for k in attrs_a:
        _compare(attrs_a[k], attrs_b[k], f"{path}.{k}", seen)


_MISSING = object()


def snapshot(obj: Any) -> Any:
    """A deep copy of `obj` to compare with later (:func:`assert_same_state`)."""
    return copy.deepcopy(obj)
