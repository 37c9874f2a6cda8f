r"""The interface shared by every online motion predictor, and the trial driver.

A predictor forecasts the positions of a joint at lead times :math:`h_1 < \dots < h_L`
frames ahead (the paper's horizon M is the lead times 1..M), with a mean and a 3L x 3L
covariance, from the positions observed so far in a trial:

.. code-block:: python

    pred.start(label)              # a new trial with action label a
    for p in positions:
        pred.observe(p)            # the newest position p(k); adaptive predictors adapt
        if pred.ready:             # on the pairs whose targets have become known
            mean, cov = pred.forecast()   # [p(k+h_1), ..., p(k+h_L)]

Protocols, run by :meth:`Predictor.run_trial`:

``causal``
    At time k the predictor has seen p(1..k) and nothing later (adaptation happens
    inside :meth:`~Predictor.observe`, from pairs whose targets are known).
``apriori``
    Forecast at k, then :meth:`~Predictor.adapt` with the full x(k+1) (the paper's
    equations; later forecasts have seen up to M-1 positions beyond their time).
``aposteriori``
    Adapt with x(k+1), then forecast the same x(k+1) (the authors' code; only to
    reproduce their stored results).

Non-adaptive predictors ignore :meth:`~Predictor.adapt`, so their three protocols agree.
"""

from __future__ import annotations

import functools
import time
from abc import ABC, abstractmethod
from typing import Any, Literal

import numpy as np

from .._validation import (
    MAX_MAGNITUDE,
    FloatArray,
    as_finite_array,
    as_positions,
    check_int,
)
from ..data.readers import same_rate
from ..data.trajectory import check_trajectory_set
from ..data.windows import MAX_FRAMES, Leads, input_vector, lead_frames, make_windows
from ..features import FeatureMap
from ..filters.errors import FilterDivergenceError
from .checks import as_position, as_scales
from .guard import Snapshot, guarded, is_guarded
from .result import TrialResult, _frozen

__all__ = [
    "PROTOCOLS",
    "Predictor",
    "Protocol",
    "network_dims",
    "residual_covariance",
    "training_windows",
]

Protocol = Literal["causal", "apriori", "aposteriori"]
PROTOCOLS: tuple[Protocol, ...] = ("causal", "apriori", "aposteriori")


class Predictor(ABC):
    r"""Base class of the online predictors.

    Subclasses implement :meth:`_forecast` and may override :meth:`_start`,
    :meth:`_observed` (causal adaptation) and :meth:`_adapt` (explicit adaptation).

    Missing frames (sensor dropouts: ``observe(None)`` or a row with NaN) are part of the
    interface. The history holds a stand-in for each missing position, extrapolated at
    constant velocity from the positions before it, and :attr:`seen` says which frames
    were observed. Predictors never adapt on a window or target that touches a missing
    frame. Those that forecast from the window (``imputes = True``) widen the forecast
    covariance across a gap of g frames by the growth of an extrapolation error,
    :math:`C_{hl} \leftarrow C_{hl}\,\frac{g+h}{h}\,\frac{g+l}{l}` for horizons h, l (a
    congruence, so the covariance stays positive semi-definite); the Kalman and particle
    filters handle a missing frame natively (a prediction without an update).

    A calibration (:meth:`calibrate`) scales the forecast covariance per horizon,
    :math:`C_{hl} \leftarrow \sqrt{c_h c_l}\, C_{hl}` (again a congruence): the scales
    are chosen on training trials so that the 95 % ellipsoids cover 95 % of the targets
    (:mod:`nnrls.evaluation.selection`).

    Parameters
    ----------
    n_past : int
        History length N used to form the window :math:`s_k`.
    horizon : int or sequence of int
        Horizon M of the forecast (lead times 1..M), or the lead times in frames
        (:func:`~nnrls.data.windows.lead_frames`). :attr:`leads` holds the lead times and
        :attr:`horizon` the farthest one.
    """

    #: Short name used in result tables.
    name: str = "predictor"
    #: Whether the predictor learns online (and so whether the protocols differ).
    adaptive: bool = False
    #: Positions needed before the first forecast (default: n_past).
    min_history: int | None = None
    #: Whether the forecast reads the (imputed) window and needs widening across gaps.
    imputes: bool = True
    #: The label table, integer label -> name ('' for unnamed), set by :meth:`set_labels`
    #: (None: any integer label is taken as it is).
    labels: dict[int, str] | None = None
    #: The label an unseen one runs as (the label of most training trials).
    fallback_label: int | None = None
    #: The frame rate (Hz) of the trials it was fitted on (None: not fitted, or mixed).
    fitted_fps: float | None = None
    #: The lists a step only appends to (a refused step truncates them back).
    _growing: tuple[str, ...] = ("_hist", "_seen")
    #: The attributes :meth:`_forecast` changes (a composite's caches of the forecast
    #: made now): a refused forecast restores them.
    _forecast_state: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Every state-changing method a subclass defines runs under the guard of
        :mod:`nnrls.predictors.guard`: a call that raises leaves the predictor, and
        everything it owns, exactly as it was."""
        super().__init_subclass__(**kwargs)
        for name, full in _GUARDED.items():
            method = cls.__dict__.get(name)
            if callable(method) and not getattr(method, "__guarded__", False):
                setattr(cls, name, guarded(full=full)(method))
        fit = cls.__dict__.get("fit")
        if callable(fit) and not getattr(fit, "__train_checked__", False):
            cls.fit = _checks_train(fit)  # type: ignore[method-assign]

    def __init__(self, n_past: int = 3, horizon: Leads = 3) -> None:
        self.n_past = check_int("n_past", n_past, maximum=MAX_FRAMES)
        #: the lead times of the forecast blocks, in frames: block l is p(k + leads[l])
        self.leads: tuple[int, ...] = lead_frames(horizon)
        #: the farthest lead time (the paper's M when the leads are 1..M)
        self.horizon: int = self.leads[-1]
        self.causal = True
        self._hist: list[FloatArray] = []
        self._seen: list[bool] = []
        self._label = 0
        #: per-horizon scales of the forecast covariance (None: not calibrated)
        self.calibration: FloatArray | None = None

    def save(self, path: Any, meta: dict[str, Any] | None = None) -> Any:
        """Write this predictor, with its adapted state, to one versioned file
        (:func:`~nnrls.predictors.load_predictor` reads it back exactly)."""
        from .persist import save_predictor

        return save_predictor(self, path, meta)

    def set_labels(self, labels: Any, fallback: int | None = None) -> Predictor:
        """Set the label table (integer -> name) and the fallback label; see
        :mod:`nnrls.predictors.labels`. Returns the predictor."""
        from .labels import check_table

        self.labels, self.fallback_label = check_table(labels, fallback)
        return self

    def calibrate(self, scales: Any) -> Predictor:
        """Scale the forecast covariance of lead time l by ``scales[l]`` (shape (L,), > 0);
        None removes the calibration. Returns the predictor."""
        if scales is None:
            self.calibration = None
            return self
        self.calibration = as_scales("scales", scales, self.n_leads)
        return self

    # ------------------------------------------------------------------ hooks
    def _start(self) -> None:  # noqa: B027 - optional hook
        """Reset per-trial state (called by :meth:`start`)."""

    def _observed(self) -> None:  # noqa: B027 - optional hook
        """React to a new position (``self._hist[-1]``); causal adaptation goes here."""

    def _adapt(self, past: FloatArray, target: FloatArray) -> None:  # noqa: B027 - optional hook
        """Adapt on an explicit pair; non-adaptive predictors do nothing."""

    @abstractmethod
    def _forecast(self) -> tuple[FloatArray, FloatArray]: ...

    @guarded(full=True)
    def fit(self, train: Any) -> Predictor:
        """Fit noise levels or other settings on training trajectories (default: none)."""
        return self

    # ------------------------------------------------------------------ API
    @property
    def n_leads(self) -> int:
        """Number of lead times L (a forecast has 3L entries)."""
        return len(self.leads)

    @property
    def ready(self) -> bool:
        """Whether enough positions have been observed to forecast."""
        need = self.n_past if self.min_history is None else self.min_history
        if len(self._hist) < need:
            return False
        return bool(np.isfinite(self._hist[-need]).all())

    @property
    def k(self) -> int:
        """Index of the newest observed position in the trial (-1 before any)."""
        return len(self._hist) - 1

    @property
    def seen(self) -> list[bool]:
        """Whether each frame of the trial so far was observed (False: missing)."""
        return list(self._seen)

    @property
    def gap(self) -> int:
        """Frames since the newest observed position (0 when p(k) was observed)."""
        for g, s in enumerate(reversed(self._seen)):
            if s:
                return g
        return len(self._seen)

    def frames_seen(self, first: int, last: int) -> bool:
        """Whether frames ``first..last`` (inclusive, trial indices) were all observed."""
        if first < 0 or last >= len(self._seen):
            return False
        return all(self._seen[first : last + 1])

    def start(self, label: int | str) -> None:
        """Start a new trial with action label `label` (an integer, or a name of the
        predictor's label table, :meth:`set_labels`)."""
        from .labels import resolve_label

        resolved = resolve_label(self, label)  # a bad label is refused before any change
        self._restart(resolved)

    @guarded(full=True)
    def _restart(self, label: int) -> None:
        self._label = label
        self._hist = []
        self._seen = []
        self._start()

    def observe(self, position: Any) -> None:
        """Observe the newest position p(k), shape (3,); None or a NaN row is a missing frame.

        (Wrappers call their experts' ``_observe_validated``: react in ``_observed``.)"""
        self._guarded_observe(as_position(position))  # validated first: a bad one changes nothing

    @guarded()
    def _guarded_observe(self, p: FloatArray | None) -> None:
        """Observe a validated position (None: missing) under the guard."""
        self._push(p)

    def _observe_validated(self, p: FloatArray | None) -> None:
        """What a wrapper hands its experts: a position it validated, as a copy of its own."""
        self._guarded_observe(None if p is None else p.copy())

    def _push(self, p: FloatArray | None) -> None:
        """Append the position (or a stand-in) and react (composites step their parts
        first)."""
        if p is None:
            self._hist.append(self._stand_in())
            self._seen.append(False)
        else:
            self._hist.append(p)
            self._seen.append(True)
        self._observed()

    def _stand_in(self) -> FloatArray:
        """The position a missing frame is replaced by: constant-velocity extrapolation.

        The network's own one-step forecast was tried as the stand-in and measured worse
        (10 % random dropouts on tv, ti, kinect and cmu: the adaptive network's MSEE rose
        2.2 to 3.6 times instead of 2.1 to 3.1; ``benchmarks/dropouts.py`` measures the
        current ratios)."""
        h = self._hist
        if not h or not np.isfinite(h[-1]).all():
            return np.full(3, np.nan)
        if len(h) < 2 or not np.isfinite(h[-2]).all():
            return h[-1].copy()
        out: FloatArray = 2.0 * h[-1] - h[-2]
        return out

    def forecast(self) -> tuple[FloatArray, FloatArray]:
        """``(mean, cov)`` of the positions at the lead times, shapes (3L,) and (3L, 3L); no
        state change."""
        if not self.ready:
            raise ValueError(
                f"forecast needs at least {self.min_history or self.n_past} observed "
                f"positions, got {sum(self._seen)}"
            )
        if not self._forecast_state or is_guarded(self):
            return self._issue()
        d = self.__dict__
        saved = Snapshot({n: d[n] for n in self._forecast_state if n in d})
        try:
            return self._issue()
        except BaseException:
            d.update(saved.value())
            raise

    def _issue(self) -> tuple[FloatArray, FloatArray]:
        """The forecast, widened across a gap, calibrated, checked finite."""
        mean, cov = self._forecast()
        if self.imputes:
            g = self._widening()
            if g > 0:
                h = np.asarray(self.leads, dtype=float)
                d = np.repeat((g + h) / h, 3)
                cov = cov * d[:, None] * d[None, :]
        if self.calibration is not None:
            r = np.repeat(np.sqrt(self.calibration), 3)
            cov = cov * r[:, None] * r[None, :]
        if not np.isfinite(mean.sum() + cov.sum()):
            raise FilterDivergenceError(
                f"{self.name}: the forecast at k = {self.k} is not finite; refusing to return it"
            )
        far = max(float(np.abs(mean).max()), float(np.sqrt(np.abs(np.diag(cov)).max())))
        if far > MAX_MAGNITUDE:  # no position is that far: a diverged filter
            raise FilterDivergenceError(
                f"{self.name}: the forecast at k = {self.k} reaches {far:.3g} m (beyond "
                f"{MAX_MAGNITUDE:g}); refusing to return it (a diverged adaptation: check "
                "its settings, e.g. lam2 and F0)"
            )
        return mean, cov

    def _widening(self) -> int:
        """The gap to widen the forecast by: frames since the newest observation, at least 1
        when the window holds a stand-in."""
        g = self.gap
        N = min(self.n_past, len(self._seen))
        if g == 0 and not all(self._seen[-N:]):
            return 1
        return g

    def adapt(self, past: Any, target: Any) -> None:
        """Adapt on the pair (window of the N positions `past`, the positions at the lead
        times, shape (3L,))."""
        pa = as_finite_array("past", past, (self.n_past, 3))
        ta = as_finite_array("target", target, (3 * self.n_leads,))
        self._guarded_adapt(pa, ta)

    @guarded()
    def _guarded_adapt(self, past: FloatArray, target: FloatArray) -> None:
        self._adapt(past, target)

    def window(self, past: FloatArray | None = None) -> FloatArray:
        """The input :math:`s_k = [p(k-N+1), ..., p(k), a, 1]` of the current time."""
        pos = np.asarray(self._hist[-self.n_past :]) if past is None else past
        return input_vector(pos.ravel(), self._label)

    @guarded(full=True)
    def run_trial(
        self, positions: Any, label: int | str, protocol: Protocol = "causal"
    ) -> TrialResult:
        """Run a whole trial under a protocol; equal to the explicit loop of steps.

        Every time k with N past positions and a position at the farthest lead time is
        scored. Rows of NaN are missing frames; the a-priori and a-posteriori protocols
        adapt only on pairs whose window and target were observed.
        """
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
        P = as_positions("positions", positions)
        if P.shape[0] == 0:
            raise ValueError("positions must hold at least one frame, got shape (0, 3)")
        N, M, L = self.n_past, self.horizon, self.n_leads
        leads = np.asarray(self.leads)
        first = max(N, self.min_history or N) - 1
        seen: np.ndarray = np.asarray(np.isfinite(P).all(axis=1))
        ks = list(range(first, P.shape[0] - M))
        means = np.full((len(ks), 3 * L), np.nan)
        covs = np.full((len(ks), 3 * L, 3 * L), np.nan)
        secs = np.zeros(len(ks))
        done = np.zeros(len(ks), dtype=bool)
        self.causal = protocol == "causal"
        try:
            self.start(label)
            row = 0
            for k in range(P.shape[0]):
                t0 = time.perf_counter()
                self.observe(P[k])
                if k < first or k + M >= P.shape[0]:
                    continue
                complete = bool(seen[k - N + 1 : k + 1].all() and seen[k + leads].all())
                target = P[k + leads].ravel()
                if protocol == "aposteriori" and complete:
                    self.adapt(P[k - N + 1 : k + 1], target)
                if self.ready:
                    means[row], covs[row] = self.forecast()
                    done[row] = True
                if protocol == "apriori" and complete:
                    self.adapt(P[k - N + 1 : k + 1], target)
                secs[row] = time.perf_counter() - t0
                row += 1
        finally:
            self.causal = True
        keep = np.flatnonzero(done)
        targets = np.array([P[k + leads].ravel() for k in ks]).reshape(len(ks), 3 * L)
        valid = np.zeros(len(ks), dtype=bool)
        for i, k in enumerate(ks):
            valid[i] = bool(seen[k - N + 1 : k + 1].all() and seen[k + leads].all())
        return TrialResult(
            _frozen(np.array(ks, dtype=np.int64)[keep]),
            _frozen(means[keep]),
            _frozen(covs[keep]),
            _frozen(targets[keep]),
            _frozen(secs[keep]),
            self._label,
            protocol,
            _frozen(valid[keep]),
            self.leads,
        )

    def __repr__(self) -> str:
        cls = type(self).__name__
        lead = (
            f"horizon={self.horizon}"
            if self.leads == tuple(range(1, self.horizon + 1))
            else (f"leads={self.leads}")
        )
        return f"{cls}(name={self.name!r}, n_past={self.n_past}, {lead})"


#: The methods a subclass may define that change state, and whether their guard copies
#: the growing lists (a call that replaces them) or saves them by length.
_GUARDED: dict[str, bool] = {
    "observe": False,
    "adapt": False,
    "fit": True,
    "run_trial": True,
    "start": True,
    "calibrate": False,
    "set_labels": False,
}


def _checks_train(fit: Any) -> Any:
    @functools.wraps(fit)
    def checked(self: Any, train: Any, *args: Any, **kwargs: Any) -> Any:
        check_trajectory_set("train", train)
        out = fit(self, train, *args, **kwargs)
        rates = sorted(float(t.fps) for t in train if t.fps)  # one rate (to 0.1 %), or None
        ok = bool(rates) and same_rate(rates[0], rates[-1])
        self.fitted_fps = rates[len(rates) // 2] if ok else None
        return out

    checked.__train_checked__ = True  # type: ignore[attr-defined]
    return checked


def training_windows(train: Any, n_past: int, horizon: Leads) -> tuple[FloatArray, FloatArray]:
    """Windows ``(S, X)`` of training trajectories (already preprocessed: no smoothing)."""
    w = make_windows(train, n_past, horizon, smooth=False)
    if len(w.S) == 0:
        need = n_past + max(lead_frames(horizon))
        raise ValueError(f"train holds no complete window of n_past={n_past} frames and the "
                         f"lead times {list(lead_frames(horizon))}: a fit needs trials with "
                         f"{need} consecutive valid (not NaN) frames")  # fmt: skip
    return w.S, w.X


def network_dims(
    feature_map: FeatureMap, n_past: int | None, horizon: Leads | None
) -> tuple[int, tuple[int, ...]]:
    """N and the lead times of a predictor built on a network: the network's own, checked.

    The network fixes the window it reads (its ``n_past``) and the lead times it forecasts
    (its ``leads``; 1..n_outputs/3 by default); a predictor that is given other values
    raises here, at construction, rather than with a shape error later.
    """
    if not isinstance(feature_map, FeatureMap):
        raise TypeError(f"feature_map must be a FeatureMap, got {type(feature_map).__name__}")
    N, leads = feature_map.n_past, feature_map.leads
    if feature_map.n_outputs != 3 * len(leads):
        raise ValueError(
            f"feature_map has {feature_map.n_outputs} outputs: a forecast needs 3 per lead "
            f"time (x, y, z), {3 * len(leads)} for the lead times {list(leads)}"
        )
    if feature_map.n_inputs != 3 * N + 2:
        raise ValueError(
            f"feature_map reads {feature_map.n_inputs} inputs, but windows of n_past={N} "
            f"have {3 * N + 2}"
        )
    if n_past is not None and n_past != N:
        raise ValueError(f"n_past={n_past} differs from the network's n_past={N}")
    if horizon is not None and lead_frames(horizon) != leads:
        raise ValueError(
            f"horizon={horizon} differs from the network's horizon {leads[-1]} (lead times "
            f"{list(leads)}, {feature_map.n_outputs} outputs)"
        )
    return N, leads


def residual_covariance(errors: FloatArray, floor: float = 1e-10) -> FloatArray:
    """Sample second moment of residuals (rows), symmetrised, with a small diagonal floor."""
    E = np.asarray(errors, dtype=float)
    if E.shape[0] == 0:
        raise ValueError("no residuals to estimate a covariance from")
    C = E.T @ E / E.shape[0]
    out: FloatArray = 0.5 * (C + C.T) + floor * np.eye(E.shape[1])
    return out
