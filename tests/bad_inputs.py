# mypy: disable-error-code="misc"
"""The bad-input sweep: bad and edge inputs over the Python API and the command line.

Each case is a :class:`Case` run by ``tests/test_bad_inputs.py`` (one test per case, so
a failure names its case) and classified:

``clear``
    a ValueError, TypeError, AttributeError (a refused assignment) or
    FilterDivergenceError whose message names the argument, with the object's state
    unchanged (the expected outcome of a bad input);
``handled``
    an edge input that is valid and handled correctly (a NaN row is a missing frame);
``unclear``
    an error of another type, or a message that does not name the argument;
``silent``
    no error where one was due, or a non-finite result;
``changed``
    an error that left the object changed.
"""

from __future__ import annotations

import pickle
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nnrls.data import Trajectory, TrajectorySet, make_windows
from nnrls.evaluation.metrics import score_trials
from nnrls.features import MLPFeatureMap
from nnrls.filters import (
    FilterDivergenceError,
    LinearRLSPAAFilter,
    RLSPAAFilter,
)
from nnrls.gaussian import confidence_ellipsoid
from nnrls.predictors import (
    ConstantVelocityPredictor,
    KalmanPredictor,
    ParticlePredictor,
    SemiAdaptivePredictor,
    StaticNetworkPredictor,
)

ERRORS = (ValueError, TypeError, AttributeError, FilterDivergenceError)


@dataclass
class Outcome:
    """One case's result."""

    area: str
    case: str
    verdict: str
    detail: str


@dataclass
class Case:
    """One case of the sweep, run when the test runs."""

    area: str
    case: str
    run: Callable[[], Outcome]

    @property
    def id(self) -> str:
        return f"{self.area}: {self.case}"


def _net() -> MLPFeatureMap:
    g = np.random.default_rng(0)
    return MLPFeatureMap(
        [(g.normal(size=(11, 6)) * 0.3, np.zeros(6))], (g.normal(size=(6, 9)) * 0.1, np.zeros(9))
    )


def _filter() -> RLSPAAFilter:
    f = RLSPAAFilter(4, 3, lam1=0.97, var_w=0.05)
    g = np.random.default_rng(1)
    for _ in range(5):
        f.step(g.normal(size=3), np.append(g.normal(size=3), 1.0))
    return f


def _snapshot(obj: Any) -> bytes:
    return pickle.dumps(obj.state_dict() if hasattr(obj, "state_dict") else obj.__dict__)


def _names(name: str, msg: str) -> bool:
    """Whether `msg` names `name` as a word ("z" in "z must ...", not in "size")."""
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", msg) is not None


def check(
    area: str,
    case: str,
    call: Callable[[Any], Any],
    names: tuple[str, ...],
    target: Callable[[], Any] | None = None,
    *,
    handled: bool = False,
) -> Case:
    """The case `call(target)`: a bad input must raise naming one of `names`, state unchanged."""
    return Case(area, case, lambda: run_check(area, case, call, names, target, handled))


def run_check(
    area: str,
    case: str,
    call: Callable[[Any], Any],
    names: tuple[str, ...],
    target: Callable[[], Any] | None,
    handled: bool,
) -> Outcome:
    """Run `call(target)` and classify the outcome."""
    obj = target() if target is not None else None
    before = _snapshot(obj) if obj is not None else b""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = call(obj)
    except ERRORS as exc:
        msg = str(exc)
        if handled:
            return Outcome(area, case, "unclear", f"refused a valid input: {msg[:120]}")
        if obj is not None and _snapshot(obj) != before:
            return Outcome(area, case, "changed", msg[:160])
        if not any(_names(n, msg) for n in names):
            return Outcome(area, case, "unclear", f"{type(exc).__name__}: {msg[:160]}")
        return Outcome(area, case, "clear", msg[:160])
    except Exception as exc:  # any other error type is unclear
        return Outcome(area, case, "unclear", f"{type(exc).__name__}: {str(exc)[:160]}")
    if handled:
        arrays = result if isinstance(result, tuple) else (result,)
        finite = all(
            np.isfinite(np.asarray(a, dtype=float)).all()
            for a in arrays
            if isinstance(a, np.ndarray)
        )
        return Outcome(area, case, "handled" if finite else "silent", "")
    return Outcome(area, case, "silent", f"accepted: {result!r}"[:160])


def filter_cases() -> list[Case]:
    out = []
    z, phi = np.zeros(3), np.array([0.1, 0.2, 0.3, 1.0])
    bad_values: list[tuple[str, Any]] = [
        ("NaN", np.array([np.nan, 0, 0, 1.0])),
        ("inf", np.array([np.inf, 0, 0, 1.0])),
        ("short", np.zeros(2)),
        ("2-D", np.zeros((4, 1))),
        ("string", "abc"),
        ("dict", {"a": 1}),
        ("complex", np.array([1j, 0, 0, 1])),
        ("empty", np.array([])),
        ("strings", ["a", "b", "c", "d"]),
    ]
    for method in ("update", "step", "predict_measurement"):
        for label, bad in bad_values:
            if method == "predict_measurement":
                out.append(
                    check(
                        "filter",
                        f"{method}(phi={label})",
                        lambda f, b=bad: f.predict_measurement(b),
                        ("phi",),
                        _filter,
                    )
                )
                continue
            bz = bad[:3] if isinstance(bad, np.ndarray) and bad.shape == (4,) else bad
            out.append(
                check(
                    "filter",
                    f"{method}(z={label})",
                    lambda f, b=bz, m=method: getattr(f, m)(b, phi),
                    ("z",),
                    _filter,
                )
            )
            out.append(
                check(
                    "filter",
                    f"{method}(phi={label})",
                    lambda f, b=bad, m=method: getattr(f, m)(z, b),
                    ("phi",),
                    _filter,
                )
            )
        for label, bad in (
            ("negative", -1.0),
            ("complex", 1j),
            ("asymmetric", np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])),
            ("shape", np.ones((2, 2))),
        ):
            out.append(
                check(
                    "filter",
                    f"{method}(var_w={label})",
                    lambda f, b=bad, m=method: (
                        getattr(f, m)(z, phi, R=b)
                        if m != "predict_measurement"
                        else f.predict_measurement(phi, b)
                    ),
                    ("R",),
                    _filter,
                )
            )
    options: list[tuple[str, Any]] = [
        ("lam1", -1.0),
        ("lam1", 0.0),
        ("lam1", 1.5),
        ("lam1", "0.9"),
        ("lam1", np.nan),
        ("lam1", True),
        ("lam2", -0.1),
        ("lam2", 2.5),
        ("lam2", np.nan),
        ("F0", -1.0),
        ("F0", 0.0),
        ("F0", 1j),
        ("F0", np.nan),
        ("F0", np.zeros((4, 4))),
        ("F0", np.array([[1.0, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
        ("F0", np.eye(3)),
        ("F0", "big"),
        ("var_w", -1.0),
        ("var_w", 1j),
        ("var_w", [1.0, 1.0]),
        ("window", 0),
        ("window", -1),
        ("window", 1.5),
        ("window", "10"),
        ("msee", "fast"),
        ("anti_windup", "trace"),
        ("anti_windup", "yes"),
        ("anti_windup", True),
        ("drift", "False"),
        ("drift", 1),
        ("drift", None),
        ("on_divergence", "ignore"),
        ("lamda", 0.9),
    ]
    for key, value in options:
        out.append(
            check(
                "filter",
                f"RLSPAAFilter({key}={value!r})",
                lambda _, k=key, v=value: RLSPAAFilter(4, 3, **{k: v}),
                (key, "options"),
            )
        )
    for label, th in (
        ("shape", np.zeros((4, 3))),
        ("NaN", np.full((3, 4), np.nan)),
        ("complex", np.zeros((3, 4)) * 1j),
    ):
        out.append(
            check(
                "filter",
                f"RLSPAAFilter(theta={label})",
                lambda _, t=th: RLSPAAFilter(4, 3, theta=t),
                ("theta",),
            )
        )
    for label, x0 in (("shape", np.eye(3)), ("indefinite", -np.eye(12))):
        out.append(
            check(
                "filter",
                f"LinearRLSPAAFilter(X_theta0={label})",
                lambda _, x=x0: LinearRLSPAAFilter(12, 3, X_theta0=x),
                ("X_theta0",),
            )
        )
    for label, n in (("n_features=0", 0), ("n_features=4.0", 4.0), ("n_features='4'", "4")):
        out.append(
            check(
                "filter",
                f"RLSPAAFilter({label})",
                lambda _, v=n: RLSPAAFilter(v, 3),
                ("n_features",),
            )
        )
    setters: list[tuple[str, Any, str]] = [
        ("lam1", -5, "lam1"),
        ("lam2", 3.0, "lam2"),
        ("gain", -np.eye(4), "gain"),
        ("gain", np.eye(3), "gain"),
        ("F", np.eye(4), "gain"),
        ("Q", np.eye(12), "Q"),
        ("H", "nonsense", "H"),
        ("theta", np.full((3, 4), np.nan), "theta"),
        ("W", -np.eye(3), "W"),
        ("R", -np.eye(3), "R"),
        ("P", -np.eye(12), "P"),
        ("x", np.zeros(5), "x"),
        ("config", "fast", "config"),
    ]
    for attr, value, name in setters:
        out.append(
            check(
                "filter",
                f"f.{attr} = {np.shape(value)}-shaped {type(value).__name__}",
                lambda f, a=attr, v=value: setattr(f, a, v),
                (name,),
                _filter,
            )
        )
    for attr, idx in (("gain", (0, 0)), ("x", 0), ("P", (0, 0)), ("theta", (0, 0))):
        out.append(
            check(
                "filter",
                f"f.{attr}[...] = -7 (in place)",
                lambda f, a=attr, i=idx: getattr(f, a).__setitem__(i, -7.0),
                (attr,),
                _filter,
            )
        )
    good = _filter().state_dict()
    bad_states: list[tuple[str, dict[str, Any], str]] = [
        ("lam1=-1", {"lam1": -1.0}, "lam1"),
        ("lam2=5", {"lam2": 5.0}, "lam2"),
        ("msee unknown", {"msee": "fast"}, "msee"),
        ("anti_windup unknown", {"anti_windup": "x"}, "anti_windup"),
        ("window=0", {"window": 0}, "window"),
        ("k=2.5", {"k": 2.5}, "k"),
        ("F indefinite", {"gain": -np.eye(4)}, "gain"),
        ("W indefinite", {"W": -np.eye(3)}, "W"),
        ("F0 singular", {"F0": np.zeros((4, 4))}, "F0"),
        ("theta NaN", {"theta": np.full((3, 4), np.nan)}, "theta"),
        ("missing keys", {"theta": None}, "theta"),
    ]
    for label, change, name in bad_states:
        state = {**good, **change}
        if label == "missing keys":
            state = {"theta": good["theta"]}
        out.append(
            check(
                "filter",
                f"load_state_dict({label})",
                lambda f, s=state: f.load_state_dict(s),
                (name, "missing"),
                _filter,
            )
        )
    phis = np.column_stack([np.ones((6, 3)), np.ones(6)])
    phis_nan = phis.copy()
    phis_nan[3, 1] = np.nan
    out.append(
        check(
            "filter",
            "batch_filter(NaN phi row)",
            lambda f: f.batch_filter(np.zeros((6, 3)), phis_nan),
            ("phi",),
            _filter,
        )
    )
    out.append(
        check(
            "filter",
            "batch_filter(lengths differ)",
            lambda f: f.batch_filter(np.zeros((5, 3)), phis),
            ("same length",),
            _filter,
        )
    )
    out.append(
        check(
            "filter",
            "update(None) is a missing measurement",
            lambda f: f.update(None, phi),
            (),
            _filter,
            handled=True,
        )
    )
    out.append(
        check(
            "filter",
            "LinearRLSPAAFilter.update(H wrong shape)",
            lambda f: f.update(np.zeros(2), np.zeros((6, 2))),
            ("H",),
            lambda: LinearRLSPAAFilter(6, 2),
        )
    )
    return out


def data_cases() -> list[Case]:
    out = []
    P = np.zeros((5, 3))
    data_bad: list[tuple[str, dict[str, Any], str]] = [
        ("label=1.5", {"label": 1.5}, "label"),
        ("label=None", {"label": None}, "label"),
        ("label='walk'", {"label": "walk"}, "label"),
        ("label=True", {"label": True}, "label"),
        ("timestamps NaN", {"timestamps": np.array([0, np.nan, 2, 3, 4.0])}, "timestamps"),
        ("timestamps decreasing", {"timestamps": np.array([0, 2, 1, 3, 4.0])}, "timestamps"),
        ("timestamps shape", {"timestamps": np.zeros(4)}, "timestamps"),
        ("fps=0", {"fps": 0.0}, "fps"),
        ("fps=-1", {"fps": -1.0}, "fps"),
        ("fps=NaN", {"fps": np.nan}, "fps"),
        ("trial_id=''", {"trial_id": ""}, "trial_id"),
    ]
    for label, kwargs, name in data_bad:
        kw: dict[str, Any] = {"positions": P, "label": 1, "trial_id": "a", **kwargs}
        out.append(check("data", f"Trajectory({label})", lambda _, k=kw: Trajectory(**k), (name,)))
    for label, pos, name in [
        ("inf", np.full((3, 3), np.inf), "positions"),
        ("complex", np.zeros((3, 3)) * 1j, "positions"),
        ("shape", np.zeros((3, 2)), "positions"),
        ("strings", [["a", "b", "c"]], "positions"),
    ]:
        out.append(
            check(
                "data",
                f"Trajectory(positions={label})",
                lambda _, p=pos: Trajectory(p, 1, "a"),
                (name,),
            )
        )
    nan_rows = np.zeros((5, 3))
    nan_rows[2] = np.nan
    out.append(
        check(
            "data",
            "Trajectory(NaN row = missing frame)",
            lambda _: Trajectory(nan_rows, 1, "a").missing.astype(float),
            (),
            handled=True,
        )
    )
    out.append(
        check(
            "data",
            "TrajectorySet(duplicate ids)",
            lambda _: TrajectorySet([Trajectory(P, 1, "a"), Trajectory(P, 1, "a")]),
            ("trial ids",),
        )
    )
    out.append(
        check(
            "data",
            "TrajectorySet(not trajectories)",
            lambda _: TrajectorySet([P]),  # type: ignore[list-item]
            ("Trajectory",),
        )
    )
    out.append(
        check(
            "data",
            "make_windows(n_past=0)",
            lambda _: make_windows([Trajectory(P, 1, "a")], n_past=0),
            ("n_past",),
        )
    )
    out.append(
        check(
            "data",
            "confidence_ellipsoid(level=1.5)",
            lambda _: confidence_ellipsoid(np.zeros(3), np.eye(3), level=1.5),
            ("level",),
        )
    )
    out.append(
        check(
            "data",
            "confidence_ellipsoid(horizon=0)",
            lambda _: confidence_ellipsoid(np.zeros(9), np.eye(9), horizon=0),
            ("horizon",),
        )
    )
    return out


def predictor_cases() -> list[Case]:
    out = []
    net = _net()
    for label, make, name in [
        ("ParticlePredictor(q=-1)", lambda: ParticlePredictor(q=-1.0), "q"),
        ("ParticlePredictor(r=0)", lambda: ParticlePredictor(r=0.0), "r"),
        (
            "ParticlePredictor(n_particles=1)",
            lambda: ParticlePredictor(n_particles=1),
            "n_particles",
        ),
        (
            "ParticlePredictor(roughening=-1)",
            lambda: ParticlePredictor(roughening=-1.0),
            "roughening",
        ),
        ("ParticlePredictor(seed=-1)", lambda: ParticlePredictor(seed=-1), "seed"),
        ("ParticlePredictor(motion='x')", lambda: ParticlePredictor(motion="x"), "motion"),  # type: ignore[arg-type]
        ("KalmanPredictor(model='x')", lambda: KalmanPredictor("x"), "model"),  # type: ignore[arg-type]
        ("KalmanPredictor(q=-1)", lambda: KalmanPredictor(q=-1.0), "q"),
        (
            "SemiAdaptive(noise_floor=-1)",
            lambda: SemiAdaptivePredictor(net, noise_floor=-1.0),
            "noise_floor",
        ),
        ("SemiAdaptive(mode='x')", lambda: SemiAdaptivePredictor(net, mode="x"), "mode"),  # type: ignore[arg-type]
        ("SemiAdaptive(reset='x')", lambda: SemiAdaptivePredictor(net, reset="x"), "reset"),  # type: ignore[arg-type]
        ("SemiAdaptive(F0='x')", lambda: SemiAdaptivePredictor(net, F0="x"), "F0"),
        ("SemiAdaptive(n_past=4)", lambda: SemiAdaptivePredictor(net, n_past=4), "n_past"),
        ("SemiAdaptive(lam1=2)", lambda: SemiAdaptivePredictor(net, lam1=2.0), "lam1"),
        (
            "SemiAdaptive(drift='False')",
            lambda: SemiAdaptivePredictor(net, drift="False"),
            "drift",
        ),
        (
            "StaticNetwork(derivative_step=-1)",
            lambda: StaticNetworkPredictor(net, derivative_step=-1.0),
            "derivative_step",
        ),
    ]:
        out.append(check("predictors", label, lambda _, mk=make: mk(), (name,)))

    def started() -> ConstantVelocityPredictor:
        p = ConstantVelocityPredictor(cov=1e-4)
        p.start(1)
        p.observe(np.zeros(3))
        return p

    for label, value in [
        ("inf", [0, np.inf, 0]),
        ("shape", [0, 0]),
        ("complex", [1j, 0, 0]),
        ("string", "abc"),
    ]:
        out.append(
            check(
                "predictors",
                f"observe({label})",
                lambda p, v=value: p.observe(v),
                ("position",),
                started,
            )
        )
    out.append(
        check(
            "predictors",
            "observe(None) is a missing frame",
            lambda p: (p.observe(None), np.asarray(p.seen, float))[1],
            (),
            started,
            handled=True,
        )
    )
    out.append(
        check("predictors", "start(label=1.5)", lambda p: p.start(1.5), ("label",), started)
    )
    out.append(
        check(
            "predictors",
            "run_trial(protocol='future')",
            lambda p: p.run_trial(np.zeros((9, 3)), 1, "future"),
            ("protocol",),
            started,
        )
    )
    out.append(
        check(
            "predictors",
            "run_trial(positions (T, 2))",
            lambda p: p.run_trial(np.zeros((9, 2)), 1),
            ("positions",),
            started,
        )
    )
    short = [ConstantVelocityPredictor(cov=1e-4).run_trial(np.zeros((5, 3)), 1)]
    out.append(
        check(
            "predictors",
            "score_trials(trials shorter than N+M+1)",
            lambda _: score_trials(short, 3),
            ("shorter than",),
        )
    )
    return out


def sweep() -> list[Case]:
    """All cases."""
    from tests.bad_inputs_classes import cases as class_cases
    from tests.bad_inputs_cli import cli_cases, environment_cases, file_cases, pipe_case
    from tests.bad_inputs_more import cases as more_cases

    g = np.random.default_rng(5)
    t = np.arange(40)[:, None] * 0.01
    train = TrajectorySet(
        [Trajectory(np.hstack([t, np.sin(t + i), 0 * t]) + 0.001 * g.normal(size=(40, 3)),
                    1 + i % 2, f"tr{i}") for i in range(4)]
    )  # fmt: skip
    return (
        filter_cases()
        + more_cases(check, _net(), train)
        + class_cases(check)
        + data_cases()
        + predictor_cases()
        + file_cases()
        + cli_cases()
        + environment_cases()
        + [pipe_case()]
    )
