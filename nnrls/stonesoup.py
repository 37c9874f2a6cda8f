r"""nnrls in Stone Soup: a :class:`stonesoup.predictor.Predictor` backed by an nnrls predictor.

Stone Soup (``pip install 'nnrls[stonesoup]'``) builds trackers from parts: an
initiator, a data associator (a hypothesiser with a predictor and an updater), an updater
and a deleter. :class:`NNRLSPredictor` is the predictor part: give it any fitted nnrls
predictor (the recommended ``mix-cv``, fitted by ``nnrls train``, or any other), and a
Stone Soup tracker forecasts each track's next position with it instead of a kinematic
model. nnrls registers this module as the Stone Soup plugin ``nnrls`` (the entry point
group ``stonesoup.plugins``), so that it is also importable as
``stonesoup.plugins.nnrls``.

The state of a track is the joint's position (3,) in metres, measured directly
(``LinearGaussian(ndim_state=3, mapping=(0, 1, 2), ...)``). Each track gets its own copy
of the nnrls predictor, which observes the track's positions as the track grows: the
mean of each update (the tracker's estimate), and a missing frame for each step the
tracker coasted on its prediction (no detection associated). The prediction of a track
``timestamp - t`` ahead (h frames at `fps`, 1 <= h <= M) is the forecast of horizon h,
with the covariance

.. math::

    P_{k+h|k} = C_h + P_{k|k},

the forecast's own covariance :math:`C_h` (the MSEE, calibrated) plus that of the position
it starts from (the forecast moves with the window, to first order one for one). Until
a track holds the N positions a forecast needs, it is extrapolated at constant velocity
with the covariance widened by `startup_variance` per axis.

Examples
--------
>>> import datetime
>>> from stonesoup.types.track import Track
>>> from stonesoup.types.state import GaussianState
>>> from nnrls.predictors import KalmanPredictor
>>> ss = NNRLSPredictor(predictor=KalmanPredictor("cv", q=1e-4, r=1e-4), fps=30.0)
>>> t0 = datetime.datetime(2026, 1, 1)
>>> track = Track([GaussianState(np.full(3, 0.01 * k), 1e-4 * np.eye(3),
...                              timestamp=t0 + datetime.timedelta(seconds=k / 30))
...                for k in range(5)])
>>> pred = ss.predict(track, timestamp=t0 + datetime.timedelta(seconds=5 / 30))
>>> np.asarray(pred.state_vector, dtype=float).ravel().round(3)
array([0.05, 0.05, 0.05])
"""

from __future__ import annotations

import copy
import datetime
import warnings
from typing import Any

import numpy as np
from stonesoup.base import Property
from stonesoup.models.transition import TransitionModel
from stonesoup.predictor import Predictor as StoneSoupPredictor
from stonesoup.types.prediction import GaussianStatePrediction, Prediction
from stonesoup.types.state import State, StateMutableSequence

from ._validation import (
    MAX_MAGNITUDE,
    FloatArray,
    as_covariance,
    as_finite_array,
    check_int,
    check_range,
)
from .data.readers import same_rate
from .data.trajectory import check_trajectory_set
from .predictors import Predictor
from .predictors.labels import describe_table

__all__ = ["NNRLSPredictor", "fit_constant_velocity"]


class _Run:
    """One track's copy of the nnrls predictor and how much of the track it has seen."""

    def __init__(self, template: Predictor, label: int | str) -> None:
        self.pred = copy.deepcopy(template)
        self.pred.start(label)
        self.fed = 0
        self.last: Any = None
        self.positions: list[FloatArray] = []


class NNRLSPredictor(StoneSoupPredictor):  # type: ignore[misc]
    """A Stone Soup predictor whose motion model is a fitted nnrls predictor (see the module).

    Give the nnrls predictor, the frame rate it was fitted at, and the action label of the
    tracked motion (a number, or a name of the predictor's label table).
    """

    predictor: Predictor = Property(doc="a fitted nnrls predictor (each track runs a copy)")
    fps: float = Property(doc="the frame rate (Hz) the nnrls predictor was fitted at")
    label: Any = Property(
        default=None,
        doc="the action label of the tracked motion (default: the predictor's fallback "
        "label, said in a warning when its table holds several)",
    )
    startup_variance: float = Property(
        default=1e-3, doc="variance (m^2 per axis) added while a track is too short to forecast"
    )
    transition_model: TransitionModel = Property(
        default=None, doc="not used: the nnrls predictor is the motion model"
    )

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not isinstance(self.predictor, Predictor):
            raise TypeError(
                f"predictor must be an nnrls Predictor, got {type(self.predictor).__name__}"
            )
        check_range("fps", self.fps, 0.0, np.inf, low_open=True, high_open=True)
        fitted = self.predictor.fitted_fps
        if fitted is not None and not same_rate(float(self.fps), fitted):
            warnings.warn(
                f"fps={self.fps:g} but the predictor was fitted on {fitted:g} fps trials: "
                f"its lead times are frames of {fitted:g} fps (give fps={fitted:g}, or fit "
                "it on trials at this rate)",
                UserWarning,
                stacklevel=2,
            )
        check_range("startup_variance", self.startup_variance, 0.0, MAX_MAGNITUDE)
        table = self.predictor.labels
        if self.label is None:
            fallback = self.predictor.fallback_label
            self.label = fallback if fallback is not None else (min(table) if table else 1)
            if table is not None and len(table) > 1:
                known = describe_table(table)
                warnings.warn(
                    f"no label given: the tracks run as label {self.label}, the predictor's "
                    f"fallback (its labels: {known}; give label=...)",
                    UserWarning,
                    stacklevel=2,
                )
        if 1 not in self.predictor.leads:
            warnings.warn(
                f"the predictor forecasts {list(self.predictor.leads)} frames ahead, not 1: a "
                "tracker at the data's rate asks 1 frame ahead (fit it with that lead time "
                f"too, e.g. --lead-ms {1000 / float(self.fps):.3g} 100 250 500)",
                UserWarning,
                stacklevel=2,
            )
        # one copy started with the label: a bad label fails here, an unseen one warns
        # here once (the tracks' copies inherit that it was warned of)
        self._template = copy.deepcopy(self.predictor)
        self._template.start(self.label)
        self._runs: dict[str, _Run] = {}
        self._cache: dict[tuple[str, int, Any], GaussianStatePrediction] = {}

    def _frames(self, a: datetime.datetime, b: datetime.datetime) -> int:
        try:
            return round((b - a).total_seconds() * self.fps)
        except TypeError as exc:  # naive against aware
            raise ValueError(
                f"timestamps must be all naive or all time-zone aware ({exc})"
            ) from exc

    def _run(self, track: StateMutableSequence) -> _Run:
        key = str(getattr(track, "id", id(track)))
        run = self._runs.get(key)
        if run is None:
            run = self._runs[key] = _Run(self._template, self.label)
        for state in track.states[run.fed :]:
            if run.last is not None and state.timestamp is not None:
                for _ in range(self._frames(run.last, state.timestamp) - 1):
                    run.pred.observe(None)  # frames without any state
            vec = np.asarray(state.state_vector)
            if vec.size != 3:
                raise ValueError(
                    f"NNRLSPredictor tracks a position: the state must have 3 dimensions, "
                    f"got {vec.size}"
                )
            position = as_finite_array("state_vector", vec.reshape(3), (3,))
            run.pred.observe(None if isinstance(state, Prediction) else position)
            run.positions.append(position)
            run.fed += 1
            run.last = state.timestamp
        return run

    def predict(
        self, prior: Any, timestamp: datetime.datetime | None = None, **kwargs: Any
    ) -> GaussianStatePrediction:
        """The prediction of the track `prior` at `timestamp` (see the module).

        Raises
        ------
        TypeError
            If `prior` is a single state, not the track (Stone Soup's hypothesisers pass
            the track).
        ValueError
            If `timestamp` is more than the predictor's horizon M frames ahead, or before
            the track's last state.
        """
        if isinstance(prior, State) or not isinstance(prior, StateMutableSequence):
            raise TypeError(
                "NNRLSPredictor.predict needs the track (a StateMutableSequence), which "
                f"carries the history the forecast reads; got a {type(prior).__name__}"
            )
        if len(prior) == 0:
            raise ValueError("NNRLSPredictor.predict needs a track with at least one state")
        state = prior.state
        if not hasattr(state, "covar"):
            raise TypeError(
                f"NNRLSPredictor needs Gaussian states (GaussianState, with a covar), got a "
                f"{type(state).__name__}"
            )
        if timestamp is not None and not isinstance(timestamp, datetime.datetime):
            raise TypeError(f"timestamp must be a datetime, got {type(timestamp).__name__}")
        if timestamp is not None and state.timestamp is None:
            raise ValueError(
                "the track's states have no timestamps: give every state a timestamp (the "
                "forecast's lead time is read from them)"
            )
        key = (str(getattr(prior, "id", id(prior))), len(prior), timestamp)
        if key in self._cache:
            return self._cache[key]
        h = (
            0
            if timestamp is None or state.timestamp is None
            else self._frames(state.timestamp, timestamp)
        )
        leads = tuple(self.predictor.leads)
        if h < 0:
            raise ValueError(
                f"timestamp {timestamp} is before the track's last state ({state.timestamp}): "
                "a prediction is for the track's time or later"
            )
        if h != 0 and h not in leads:
            raise ValueError(
                f"NNRLSPredictor forecasts 0 or {', '.join(map(str, leads))} frames ahead at "
                f"{self.fps:g} fps (the predictor's lead times), asked for {h} frames "
                f"({1000 * h / self.fps:.4g} ms): fit it with that lead time (--lead-ms)"
            )
        P = as_covariance("covar", state.covar, 3)
        run = self._run(prior)
        mean: FloatArray
        cov: FloatArray
        if h == 0:
            mean, cov = run.positions[-1], np.zeros((3, 3))
        elif run.pred.ready:
            m, C = run.pred.forecast()
            li = leads.index(h)  # the block of lead time h (leads may be gapped)
            sl = slice(3 * li, 3 * li + 3)
            mean, cov = m[sl], C[sl, sl]
        else:
            pos = run.positions
            v = pos[-1] - pos[-2] if len(pos) >= 2 else np.zeros(3)
            mean = pos[-1] + h * v
            cov = self.startup_variance * h * np.eye(3) + (4.0 if len(pos) >= 2 else 0.0) * P
        out = GaussianStatePrediction(
            mean.reshape(3, 1), cov + P, timestamp=timestamp, transition_model=None
        )
        if len(self._cache) > 10_000:
            self._cache.clear()
        self._cache[key] = out
        return out


def fit_constant_velocity(train: Any, fps: float, max_frames: int = 5000) -> tuple[float, float]:
    """Stone Soup's :class:`~stonesoup.models.transition.linear.ConstantVelocity` noise
    ``q`` (m^2 s^-3) and a position noise ``r`` (m^2), fitted by maximum innovation
    likelihood on training trajectories (per axis, all trials at once; at most
    `max_frames` frames of whole trials): the baseline's fair tuning.

    Examples
    --------
    >>> from nnrls.data import generate_ti
    >>> q, r = fit_constant_velocity(generate_ti(trials_per_class=2, seed=0), fps=20.0)
    >>> q > 0 and r > 0
    True
    """
    from scipy.optimize import minimize
    from stonesoup.models.transition.linear import ConstantVelocity

    check_range("fps", fps, 0.0, np.inf, low_open=True, high_open=True)
    check_trajectory_set("train", train)
    check_int("max_frames", max_frames)
    series, used = [], 0
    for tr in train:
        P = np.asarray(tr.positions, dtype=float)
        if len(P) >= 3:
            series += [P[:, a] for a in range(3)]
            used += len(P)
        if used >= max_frames:
            break
    if not series:
        raise ValueError("fit_constant_velocity needs trajectories of at least 3 frames")
    T = max(len(s) for s in series)
    Z = np.full((len(series), T), np.nan)
    for i, s in enumerate(series):
        Z[i, : len(s)] = s
    dt = datetime.timedelta(seconds=1.0 / fps)

    def nll(params: FloatArray) -> float:
        q, r = np.exp(params)
        cv = ConstantVelocity(q)
        F, Q = np.asarray(cv.matrix(time_interval=dt)), np.asarray(cv.covar(time_interval=dt))
        x = np.column_stack([np.nan_to_num(Z[:, 0]), np.zeros(len(Z))])
        C = np.broadcast_to(np.diag([r, 1.0]), (len(Z), 2, 2)).copy()
        total = 0.0
        for k in range(1, T):
            x = x @ F.T
            C = F @ C @ F.T + Q
            z = Z[:, k]
            on = np.isfinite(z)
            S = C[:, 0, 0] + r
            y = np.where(on, z - x[:, 0], 0.0)
            total += float(np.sum(on * 0.5 * (np.log(2 * np.pi * S) + y * y / S)))
            K = C[:, :, 0] / S[:, None] * on[:, None]
            x = x + K * y[:, None]
            C = C - K[:, :, None] * C[:, None, 0, :]
        return total

    res = minimize(nll, np.log([1e-2, 1e-5]), method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-3})  # fmt: skip
    q, r = (float(v) for v in np.exp(res.x))
    return q, r
