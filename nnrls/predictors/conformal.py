r"""Online calibration of the forecast ellipsoids: adaptive conformal inference per lead.

Adaptive conformal inference (Gibbs and Candès, "Adaptive conformal inference under
distribution shift", NeurIPS 2021) on the squared Mahalanobis radius of each lead time.
For lead l, when :math:`p(k)` arrives, the base predictor's forecast of it made at
:math:`k - h_l` gives the score :math:`s = d^2 = e^T C_{ll}^{-1} e`,
:math:`e = p(k) - \mu_l`, under its 3 x 3 block. With the threshold :math:`q_l` in force
when that forecast was issued,

.. math::

    \mathrm{err} = \mathbb 1[s > q_l], \qquad
    \alpha_l \leftarrow \alpha_l + \gamma\,(\alpha - \mathrm{err}), \qquad
    \alpha = 1 - \text{level},

and the next threshold is the conformal :math:`(1-\alpha_l)` quantile of the last
``window`` scores, the :math:`\lceil (1-\alpha_l)(n+1)\rceil`-th smallest of n (infinite
when that rank exceeds n, in particular when :math:`\alpha_l \le 0`). The issued
covariance scales lead l by :math:`c_l = q_l / \chi^2_3(\text{level})`, as the congruence
:math:`C_{hl} \leftarrow \sqrt{c_h c_l}\,C_{hl}` (so it stays positive semi-definite), and
the `level` ellipsoid of the issued forecast is exactly :math:`\{s \le q_l\}`.

Guarantee (Gibbs and Candès, Proposition 4.1): over T scored rounds of a lead, for any
sequence of data, :math:`|\frac1T\sum_t \mathrm{err}_t - \alpha| \le
\frac{\max(\alpha_1, 1-\alpha_1) + \gamma}{\gamma T}`, because
:math:`\alpha_{T+1} - \alpha_1 = \gamma \sum_t (\alpha - \mathrm{err}_t)` and
:math:`\alpha_t` stays in :math:`[-\gamma, 1 + \gamma]`. The last step needs an
infinite radius whenever :math:`\alpha_t \le 0`; here the radius is then the largest
score in the window (an infinite or 10^4-fold ellipsoid after a run of misses, as at the
start of an unusual trial, is of no use to a planner), and :math:`c_l` stays within
``max_scale`` and its inverse. So the bound holds as long as no score exceeds the
window's largest while :math:`\alpha_l \le 0` (the state says whether it did:
:attr:`ConformalCalibrator.alpha_min` and ``alpha_max``). Until a lead has
:math:`\lceil 1/\alpha\rceil - 1` scores its scale is the warm start (unless
:math:`\alpha_l \le 0`, where it is the cap as always).
"""

from __future__ import annotations

import copy
import math
from typing import Any, ClassVar, Literal

import numpy as np

from .._validation import (
    MAX_MAGNITUDE,
    FloatArray,
    check_choice,
    check_int,
    check_range,
    reject_non_real,
)
from ..gaussian import chi2_quantile
from .aggregation import due
from .base import Predictor
from .checks import as_scales
from .conformal_kernel import aci_round

__all__ = ["ConformalCalibrator", "ConformalPredictor", "squared_radii"]


class ConformalCalibrator:
    r"""The state of adaptive conformal inference on L leads (no predictor attached).

    Parameters
    ----------
    n_leads : int
    level : float, default 0.95
        Target coverage of the ellipsoids, in (0, 1).
    gamma : float, default 0.005
        Step size :math:`\gamma` in (0, 1).
    window : int or None, default 1000
        Number of most recent scores per lead the quantile is taken over (None: all).
    warm_start : float or array_like of shape (n_leads,), default 1.0
        Covariance scale of each lead until it has enough scores (e.g. from training
        residuals).
    max_scale : float, default 1e4
        Cap of the scale (> 1); its inverse is the floor.
    dim : int, default 3
        Dimension of a lead's block (the chi-square degrees of freedom).

    Examples
    --------
    >>> cal = ConformalCalibrator(2, level=0.9, gamma=0.05)
    >>> rng = np.random.default_rng(0)
    >>> for _ in range(2000):
    ...     s = cal.scales.copy()
    ...     cal.update(4.0 * rng.chisquare(3, size=2), s, np.ones(2, dtype=bool))
    >>> np.round(cal.coverage, 2)
    array([0.9, 0.9])
    """

    #: what follows from the options (a model file's copy is checked against it)
    _derived = ("target", "chi2", "n_warm")

    def __init__(
        self,
        n_leads: int,
        *,
        level: float = 0.95,
        gamma: float = 0.005,
        window: int | None = 1000,
        warm_start: Any = 1.0,
        max_scale: float = 1e4,
        dim: int = 3,
    ) -> None:
        self.n_leads = check_int("n_leads", n_leads, maximum=10**6)
        self.level = check_range("level", level, 0.0, 1.0, low_open=True, high_open=True)
        self.gamma = check_range("gamma", gamma, 0.0, 1.0, low_open=True, high_open=True)
        self.window = None if window is None else check_int("window", window)
        self.max_scale = check_range(
            "max_scale", max_scale, 1.0, np.inf, low_open=True, high_open=True
        )
        self.dim = check_int("dim", dim)
        self.warm_start = _warm(warm_start, self.n_leads, self.max_scale)
        self.target = 1.0 - self.level
        self.chi2 = chi2_quantile(self.level, self.dim)
        self.n_warm = max(1, math.ceil(1.0 / self.target) - 1)
        self.reset()

    def reset(self) -> None:
        """Forget every score and return to the warm start."""
        L = self.n_leads
        vars(self).pop("_fifo", None)  # the windows of an earlier layout go too
        #: :math:`\alpha_l` per lead, and the extremes it has taken
        self.alpha = np.full(L, self.target)
        self.alpha_min = self.alpha.copy()
        self.alpha_max = self.alpha.copy()
        #: scored rounds and misses per lead
        self.n_scored = np.zeros(L, dtype=np.int64)
        self.n_miss = np.zeros(L, dtype=np.int64)
        # per lead: the window's scores in arrival order (a ring from _head; no columns
        # when the window is unbounded) and the same _count scores sorted
        self._ring = np.zeros((L, self.window or 0))
        self._head = np.zeros(L, dtype=np.int64)
        self._count = np.zeros(L, dtype=np.int64)
        self._sorted = np.zeros((L, self.window or 64))
        #: the covariance scale of each lead for the next forecast
        self.scales = self.warm_start.copy()

    @property
    def coverage(self) -> FloatArray:
        """Fraction of the scored rounds whose target was inside the issued ellipsoid."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out: FloatArray = np.where(
                self.n_scored > 0, 1.0 - self.n_miss / np.maximum(self.n_scored, 1), np.nan
            )
        return out

    def update(self, scores: Any, issued: Any, mask: Any) -> None:
        """Score one round: ``scores`` (L,) squared radii under the raw blocks, ``issued``
        (L,) the scales that were in force, ``mask`` (L,) which leads were scored."""
        L = self.n_leads
        m = np.asarray(mask)
        if m.dtype != bool or m.shape != (L,):
            raise TypeError(
                f"mask must be a boolean array of shape ({L},), got {m.dtype} {m.shape}"
            )
        reject_non_real("scores", scores)
        try:
            s = np.asarray(scores, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"scores must be {L} numbers (squared radii)") from exc
        if s.shape != (L,):
            raise ValueError(f"scores must have shape ({L},), got {s.shape}")
        if not (np.isfinite(s[m]) & (s[m] >= 0) & (s[m] <= MAX_MAGNITUDE)).all():
            raise ValueError("scores must be in [0, 1e30] where mask is True")
        c = as_scales("issued", issued, L)
        rows = np.flatnonzero(m)
        self._update(rows.tolist(), s[rows].tolist(), c[rows].tolist())

    def _update(self, rows: Any, scores: Any, issued: Any) -> None:
        """:meth:`update` on the scored leads `rows` only (unique), unchecked: one
        compiled round over them (:func:`~nnrls.predictors.conformal_kernel.aci_round`;
        a sorted window makes the quantile one read)."""
        if "_fifo" in vars(self):  # a model file of the earlier layout (deques, lists)
            self._migrate()
        r = np.asarray(rows, dtype=np.int64)
        if not r.size:
            return
        n = int(self._count.max()) + 1
        if self.window is None and n > self._sorted.shape[1]:  # room for one more score
            grown = np.zeros((self.n_leads, 2 * self._sorted.shape[1]))
            grown[:, : self._sorted.shape[1]] = self._sorted
            self._sorted = grown
        par = np.array([self.gamma, self.target, self.chi2, self.max_scale])
        aci_round(r, np.asarray(scores, dtype=float), np.asarray(issued, dtype=float),
                  self.alpha, self.alpha_min, self.alpha_max, self.n_scored, self.n_miss,
                  self._ring, self._head, self._count, self._sorted, self.scales,
                  self.warm_start, par, self.n_warm)  # fmt: skip

    def _migrate(self) -> None:
        """The earlier layout's windows (a deque and a sorted list per lead) as arrays."""
        fifo: list[Any] = vars(self).pop("_fifo")
        srt: list[list[float]] = vars(self).pop("_sorted")
        L, n = self.n_leads, max([len(f) for f in fifo] + [1])
        if len(fifo) != L or len(srt) != L or [len(f) for f in fifo] != [len(x) for x in srt]:
            raise ValueError(f"the calibrator's windows do not fit its {L} leads (edited)")
        if self.window is not None and n > self.window:
            raise ValueError(f"a window of the calibrator holds more than {self.window} scores")
        self._ring = np.zeros((L, self.window or 0))
        self._head = np.zeros(L, dtype=np.int64)
        self._count = np.array([len(f) for f in fifo], dtype=np.int64)
        self._sorted = np.zeros((L, self.window or 2 * n))
        for j in range(L):
            self._sorted[j, : len(srt[j])] = srt[j]
            if self.window:
                self._ring[j, : len(fifo[j])] = list(fifo[j])

    def check_state(self) -> None:
        """Raise ValueError unless the state's arrays fit the options (a model file's
        calibrator is checked so before it is used: the compiled round does not check
        bounds); a calibrator of the earlier layout is migrated first."""
        if "_fifo" in vars(self):
            self._migrate()
        L, w = self.n_leads, self.window
        cap = self._sorted.shape[1] if isinstance(self._sorted, np.ndarray) else -1
        shapes = {"alpha": (L,), "alpha_min": (L,), "alpha_max": (L,), "scales": (L,),
                  "warm_start": (L,), "n_scored": (L,), "n_miss": (L,), "_head": (L,),
                  "_count": (L,), "_ring": (L, w or 0), "_sorted": (L, cap)}  # fmt: skip
        for name, shape in shapes.items():
            a = getattr(self, name, None)
            kind = "i" if name in ("n_scored", "n_miss", "_head", "_count") else "f"
            if not (isinstance(a, np.ndarray) and a.shape == shape and a.dtype.kind == kind
                    and a.dtype.itemsize == 8 and a.flags.c_contiguous):  # fmt: skip
                raise ValueError(f"the calibrator's {name} must be a {shape} array of "
                                 f"{'int64' if kind == 'i' else 'float64'}")  # fmt: skip
        head, count = self._head, self._count
        if cap < (w or 1) or (count < 0).any() or (count > (w or cap)).any():
            raise ValueError("the calibrator's window counts do not fit its windows")
        if ((head < 0) | (head >= max(w or 1, 1)) | ((w is None) & (head != 0))).any():
            raise ValueError("the calibrator's window heads do not fit its windows")
        full = np.arange(cap)[None, :] < count[:, None]
        if not (np.isfinite(self._sorted[full]).all() and (self._sorted[full] >= 0).all()):
            raise ValueError("the calibrator's windows hold scores that are not >= 0")


def squared_radii(e: FloatArray, C: FloatArray) -> FloatArray:
    """Squared Mahalanobis radii :math:`e_n^T C_n^{-1} e_n` of errors (n, d) under blocks
    (n, d, d) (a singular block by its pseudo-inverse): the scores of the calibration."""
    try:
        out: FloatArray = np.sum(e * np.linalg.solve(C, e[..., None])[..., 0], axis=-1)
    except np.linalg.LinAlgError:  # a singular block: its pseudo-inverse, the others solved
        out = np.empty(len(e))
        for i in range(len(e)):
            try:
                out[i] = np.sum(e[i] * np.linalg.solve(C[i], e[i][:, None])[:, 0])
            except np.linalg.LinAlgError:
                out[i] = e[i] @ np.linalg.pinv(C[i]) @ e[i]
    return out


class ConformalPredictor(Predictor):
    r"""A predictor whose ellipsoids are calibrated online by adaptive conformal inference.

    Wraps any :class:`Predictor` (an :class:`~nnrls.predictors.AggregatePredictor`
    included): the mean is the base predictor's, and each lead's covariance is scaled
    so that the `level` ellipsoids cover, in the long run, a fraction `level` of the
    targets (:mod:`nnrls.predictors.conformal`).

    Parameters
    ----------
    base : Predictor
        Copied: the wrapper owns it.
    level : float, default 0.95
    gamma : float, default 0.005
    window : int or None, default 1000
    warm_start : float or array_like of shape (n_leads,), default 1.0
    max_scale : float, default 1e4
    reset : {"keep", "trial"}, default "keep"
        Whether the calibration persists across trials (it is long-run) or restarts.
    name : str, optional
        Default: the base's name with ``+aci``.

    Attributes
    ----------
    base : Predictor
    calibrator : ConformalCalibrator

    Examples
    --------
    >>> from nnrls.predictors import ConstantVelocityPredictor
    >>> rng = np.random.default_rng(1)
    >>> P = np.cumsum(rng.normal(0, 0.01, (400, 3)), axis=0)
    >>> cp = ConformalPredictor(ConstantVelocityPredictor(horizon=2, cov=1e-6), gamma=0.02)
    >>> res = cp.run_trial(P, label=1)
    >>> bool((cp.scales > 10).all()), res.means.shape
    (True, (396, 6))
    """

    imputes = False  # the base widens its own forecasts across gaps
    _forecast_state = ("_raw", "_mu", "_blocks", "_scale", "_stamp", "_issued")

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {"reset": ("keep", "trial")}

    _derived = ("_depth", "_lead_arr", "_leads")

    def __init__(
        self,
        base: Predictor,
        *,
        level: float = 0.95,
        gamma: float = 0.005,
        window: int | None = 1000,
        warm_start: Any = 1.0,
        max_scale: float = 1e4,
        reset: Literal["keep", "trial"] = "keep",
        name: str | None = None,
    ) -> None:
        if not isinstance(base, Predictor):
            raise TypeError(f"base must be a Predictor, got {type(base).__name__}")
        check_choice("reset", reset, self._choices["reset"])
        if name is not None and not isinstance(name, str):
            raise TypeError(f"name must be a string, got {type(name).__name__}")
        super().__init__(base.n_past, base.leads)
        self.base = copy.deepcopy(base)
        self._leads = tuple(int(h) for h in base.leads)
        L = len(self._leads)
        self.calibrator = ConformalCalibrator(
            L,
            level=level,
            gamma=gamma,
            window=window,
            warm_start=warm_start,
            max_scale=max_scale,
        )
        self.reset = reset
        self.adaptive = base.adaptive
        self.min_history = base.min_history
        self.fitted_fps = base.fitted_fps  # the rate its base was fitted at
        self.name = f"{base.name}+aci" if name is None else name
        self._lead_arr = np.array(self._leads, dtype=np.int64)
        self._depth = int(self._lead_arr.max()) + 1
        self._mu = np.full((self._depth, L, 3), np.nan)
        self._blocks = np.full((self._depth, L, 3, 3), np.nan)
        self._scale = np.ones((self._depth, L))
        self._stamp = np.full(self._depth, -1, dtype=np.int64)
        self._raw: tuple[int, FloatArray, FloatArray] | None = None
        self._issued = -1

    @property
    def level(self) -> float:
        """The target coverage of the ellipsoids."""
        return self.calibrator.level

    @property
    def alpha(self) -> FloatArray:
        """:math:`\\alpha_l` per lead."""
        return self.calibrator.alpha.copy()

    @property
    def scales(self) -> FloatArray:
        """The covariance scale per lead for the next forecast."""
        return self.calibrator.scales.copy()

    @property
    def coverage(self) -> FloatArray:
        """Long-run coverage per lead of the issued `level` ellipsoids."""
        return self.calibrator.coverage

    @property
    def ready(self) -> bool:
        return self.base.ready

    def _start(self) -> None:
        self.base.causal = self.causal
        self.base.start(self._label)
        if self.reset == "trial":
            self.calibrator.reset()
        self._stamp[:] = -1
        self._raw = None
        self._issued = -1

    def _push(self, p: FloatArray | None) -> None:
        """p(k) (validated; None: missing) to the base, then to the wrapper."""
        self.base.causal = self.causal
        self.base._observe_validated(p)
        super()._push(p)

    def _observed(self) -> None:
        k = self.k
        if self._seen[k]:
            self._score(k, self._hist[k])
        self._make(k)

    def _score(self, k: int, p: FloatArray) -> None:
        slot, ok = due(k, self._lead_arr, self._stamp)
        if not ok.any():
            return
        li = np.flatnonzero(ok)
        s = slot[li]
        d2 = squared_radii(p - self._mu[s, li], self._blocks[s, li])
        self.calibrator._update(li.tolist(), d2.tolist(), self._scale[s, li].tolist())

    def _make(self, k: int) -> None:
        if not self.base.ready:
            self._raw = None
            return
        mean, cov = self.base.forecast()
        L = len(self._leads)
        slot = k % self._depth
        self._mu[slot] = mean.reshape(L, 3)
        C4 = cov.reshape(L, 3, L, 3)
        self._blocks[slot] = C4[np.arange(L), :, np.arange(L), :]
        self._scale[slot] = self.calibrator.scales
        self._stamp[slot] = k
        self._raw = (k, mean, cov)

    def _adapt(self, past: FloatArray, target: FloatArray) -> None:
        self.base.adapt(past, target)
        if self._raw is not None and self._raw[0] == self.k:
            slot = self.k % self._depth
            kept = (self._mu[slot].copy(), self._blocks[slot].copy(), self._scale[slot].copy())
            self._make(self.k)
            if self._issued == self.k:  # score what was issued
                self._mu[slot], self._blocks[slot], self._scale[slot] = kept

    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        if self._raw is None or self._raw[0] != self.k:
            self._make(self.k)
        if self._raw is None:  # pragma: no cover - guarded by ready
            raise RuntimeError("the base predictor cannot forecast")
        _, mean, cov = self._raw
        slot = self.k % self._depth
        r = np.repeat(np.sqrt(self._scale[slot]), 3)
        self._issued = self.k
        return mean.copy(), cov * r[:, None] * r[None, :]

    def fit(self, train: Any) -> ConformalPredictor:
        """Nothing to fit: the base comes fitted (warm_start can carry its residuals)."""
        return self

    def __repr__(self) -> str:
        return (
            f"ConformalPredictor(name={self.name!r}, base={self.base.name!r}, "
            f"level={self.level}, gamma={self.calibrator.gamma})"
        )


def _warm(value: Any, L: int, cap: float) -> FloatArray:
    if isinstance(value, bool):
        raise TypeError("warm_start must be a positive number or an array of shape (n_leads,)")
    reject_non_real("warm_start", value)
    try:
        w = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            "warm_start must be a positive number or an array of shape (n_leads,)"
        ) from exc
    if w.ndim == 0:
        w = np.full(L, float(w))
    if w.shape != (L,):
        raise ValueError(f"warm_start must be a number or have shape ({L},), got shape {w.shape}")
    if not (np.isfinite(w).all() and (w > 0).all() and (w <= cap).all()):
        raise ValueError(f"warm_start must be in (0, max_scale], got {w.tolist()}")
    out: FloatArray = w
    return out
