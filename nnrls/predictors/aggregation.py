r"""Online aggregation of expert predictors per lead time, with a regret guarantee.

Each expert i forecasts every lead time :math:`h_l` (``leads[l]``) with a mean
:math:`\mu_{i,l}(k)` and a covariance. The aggregate's mean for lead l is the convex
combination :math:`\hat y_l(k) = \sum_i w_{i,l}(k)\,\mu_{i,l}(k)`. When position
:math:`p(k)` arrives, every lead's forecast made at :math:`k - h_l` is scored on the
squared loss :math:`\ell(y) = \lVert p(k) - y\rVert^2`, through its gradient
:math:`g = 2(\hat y_l - p(k))` at the aggregate (the *linearized* loss): the
instantaneous regret of the aggregate against expert i is

.. math:: r_{i,l} = g^T(\hat y_l - \mu_{i,l}) \;\ge\; \ell(\hat y_l) - \ell(\mu_{i,l})

(convexity), so any bound on :math:`\sum r` bounds the regret on the squared loss too.
This competes with the best convex combination of the experts, but the direction of g
is noisy when the experts agree closely. ``loss="squared"`` scores the losses
themselves, :math:`r_{i,l} = \ell(\hat y_l) - \ell(\mu_{i,l})` (the exact regret; the
aggregate's r, :math:`\sum_i w_i r_i = \ell(\hat y) - \sum_i w_i \ell(\mu_i) \le 0`
by convexity, as the bounds need): it competes with the best single expert and
concentrates on it sooner.

``method="boa"`` (default) is Bernstein Online Aggregation with one adaptive learning
rate per expert (Wintenberger, "Optimal learning with Bernstein Online Aggregation",
Machine Learning 106, 2017; rates as in the ``opera`` R package of Gaillard and Goude):

.. math::

    E_{i} = \max_s |r_{i,s}|,\quad V_i = \sum_s r_{i,s}^2,\quad
    \eta_i = \min\Big(\frac{1}{2E_i},\ \sqrt{\frac{\log K}{V_i}}\Big),\quad
    \tilde R_i \mathrel{+}= r_{i,t} - \eta_i r_{i,t}^2,

    w_i \propto \pi_i\,\eta_i\,\exp(\eta_i \tilde R_i),

with :math:`\eta_i` the rate after round t's update. ``method="ml-poly"`` is ML-Poly
(Gaillard, Stoltz and van Erven, "A second-order bound with excess losses", COLT
2014): :math:`w_i \propto \eta_i\,(R_i)_+`, :math:`R_i = \sum_s r_{i,s}`,
:math:`\eta_i = 1/V_i`. Neither has a tuning constant, and both are invariant to the
scale of the positions. Each lead l has its own weights (one aggregation per lead).

Experts that are not ready (or whose forecast of p(k) was not made) sleep: their
:math:`r` is 0 for the round, their state is unchanged, and the weights are
renormalised over the experts that are awake. A missing p(k) scores nothing.

The forecast density is the weighted mixture's moment match, per lead,
:math:`C_{ll} = \sum_i w_{i,l}(C_{i,ll} + d_{i,l}d_{i,l}^T)` with
:math:`d_{i,l} = \mu_{i,l} - \hat y_l`, and across leads
:math:`C_{hl} = \sum_i \sqrt{w_{i,h}w_{i,l}}\,(C_{i,hl} + d_{i,h}d_{i,l}^T)`, a sum of
congruences of positive semi-definite matrices (as :class:`MixturePredictor`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from .._validation import FloatArray, check_choice
from .base import Predictor

__all__ = ["METHODS", "AggregatePredictor", "Regret", "due", "mixture_moments"]

Method = Literal["boa", "ml-poly"]
METHODS: tuple[Method, ...] = ("boa", "ml-poly")
Loss = Literal["linearized", "squared"]
LOSSES: tuple[Loss, ...] = ("linearized", "squared")
RESETS = ("trial", "keep", "label")
_TINY = 1e-300  # a floor of E and V: rates stay finite (huge) before any regret


@dataclass(frozen=True)
class Regret:
    """The aggregate's regret against each expert, per lead, over the scored rounds.

    A round of expert i and lead l is a time k with p(k) observed at which expert i's
    forecast made at ``k - leads[l]`` existed. Arrays have shape (n_experts, n_leads).

    Attributes
    ----------
    regret : numpy.ndarray
        Cumulative squared loss of the aggregate minus that of the expert.
    linearized : numpy.ndarray
        Cumulative linearized regret :math:`\\sum r_{i,l}` (an upper bound of `regret`).
    aggregate_loss, expert_loss : numpy.ndarray
        The two cumulative squared losses over the expert's rounds.
    rounds : numpy.ndarray of int
    """

    regret: FloatArray
    linearized: FloatArray
    aggregate_loss: FloatArray
    expert_loss: FloatArray
    rounds: np.ndarray

    @property
    def mean(self) -> FloatArray:
        """Regret per round (NaN where an expert has no round)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out: FloatArray = np.where(self.rounds > 0, self.regret / self.rounds, np.nan)
        return out


class AggregatePredictor(Predictor):
    r"""Online aggregation of expert predictors per lead time (BOA or ML-Poly).

    Parameters
    ----------
    experts : sequence of Predictor
        At least one fitted predictor; all with the same ``horizon`` and ``leads``. They
        are copied: the aggregate owns its experts.
    method : {"boa", "ml-poly"}, default "boa"
    reset : {"trial", "keep", "label"}, default "trial"
        Whether the weights start from the prior at every trial, carry over from trial
        to trial, or carry over from the last trial of the same label (a label not seen
        yet starts from the prior): where the best expert depends on the motion, a
        jump's weights are not a walk's.
    loss : {"linearized", "squared"}, default "linearized"
        The regret the weights follow: of the linearized squared loss (against the
        best convex combination) or of the squared loss (against the best expert).
    prior : array_like of shape (n_experts,), optional
        Positive prior weights :math:`\pi_i` (normalised); uniform by default.
    record_weights : bool, default False
        Record the weights at every step of the current trial (:attr:`weight_history`).
    name : str, optional

    Attributes
    ----------
    experts : list of Predictor
    weights : numpy.ndarray, shape (n_experts, n_leads)
        Weights of the experts awake now (0 for the others).

    Examples
    --------
    >>> from nnrls.predictors import ConstantVelocityPredictor, KalmanPredictor
    >>> agg = AggregatePredictor([ConstantVelocityPredictor(cov=1e-4), KalmanPredictor("cv")])
    >>> t = np.arange(40)[:, None] * 0.01
    >>> res = agg.run_trial(np.hstack([t, np.sin(t), 0 * t]), label=1)
    >>> res.means.shape, agg.weights.shape, bool(np.allclose(agg.weights.sum(axis=0), 1))
    ((35, 9), (2, 3), True)
    """

    name = "aggregate"
    imputes = False  # the experts widen their own forecasts across gaps
    _growing = ("_hist", "_seen", "_history")
    _forecast_state = ("_cur", "_mu", "_awake", "_agg", "_stamp", "_issued")

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {
        "method": METHODS,
        "reset": RESETS,
        "loss": LOSSES,
    }

    _derived = ("_depth", "_lead_arr", "_leads")

    def __init__(
        self,
        experts: Sequence[Predictor],
        *,
        method: Method = "boa",
        reset: Literal["trial", "keep", "label"] = "trial",
        loss: Loss = "linearized",
        prior: Any = None,
        record_weights: bool = False,
        name: str | None = None,
    ) -> None:
        if isinstance(experts, Predictor) or not isinstance(experts, Sequence):
            raise TypeError("experts must be a sequence of Predictors")
        exps = list(experts)
        if not exps or not all(isinstance(e, Predictor) for e in exps):
            raise TypeError("experts must be a sequence of at least one Predictor")
        leads, M = exps[0].leads, exps[0].horizon
        if any(e.leads != leads or e.horizon != M for e in exps):
            raise ValueError(f"experts must share the leads, got {[e.leads for e in exps]}")
        for key, value in (("method", method), ("reset", reset), ("loss", loss)):
            check_choice(key, value, self._choices[key])
        if not isinstance(record_weights, bool):
            raise TypeError(f"record_weights must be a bool, got {type(record_weights).__name__}")
        if name is not None and not isinstance(name, str):
            raise TypeError(f"name must be a string, got {type(name).__name__}")
        super().__init__(max(e.n_past for e in exps), leads)
        self.experts = [copy.deepcopy(e) for e in exps]
        rates = {e.fitted_fps for e in exps}  # the rate the experts were fitted at
        self.fitted_fps = rates.pop() if len(rates) == 1 else None
        self.method: Method = method
        self.reset = reset
        self.loss: Loss = loss
        self.record_weights = record_weights
        self._leads = tuple(int(h) for h in leads)
        K, L = len(exps), len(self._leads)
        self.prior = _prior(prior, K)
        self.adaptive = any(e.adaptive for e in self.experts)
        self.min_history = max(
            (e.min_history if e.min_history is not None else e.n_past) for e in self.experts
        )
        if name is not None:
            self.name = name
        self._lead_arr = np.array(self._leads, dtype=np.int64)
        self._lead_idx = np.arange(L)
        self._log_prior = np.log(self.prior)
        self._depth = int(self._lead_arr.max()) + 1
        self._by_label: dict[int, tuple[Any, Any, Any, Any]] = {}  # reset="label": stats
        self._stats_label: int | None = None  # the label the current stats belong to
        self._clear_weights()
        self.clear_regret()
        # forecasts made at the last `depth` times, to score when their targets arrive
        self._mu = np.full((self._depth, K, L, 3), np.nan)
        self._awake = np.zeros((self._depth, K), dtype=bool)
        self._agg = np.full((self._depth, L, 3), np.nan)
        self._stamp = np.full(self._depth, -1, dtype=np.int64)
        self._cur: tuple[int, FloatArray, FloatArray, np.ndarray, FloatArray] | None = None
        self._issued = -1
        self._history: list[tuple[int, FloatArray]] = []

    # ------------------------------------------------------------------ state
    @property
    def ready(self) -> bool:
        """Whether at least one expert can forecast."""
        if self._cur is not None and self._cur[0] == self.k:
            return bool(self._cur[3].any())
        return any(e.ready for e in self.experts)

    def _clear_weights(self) -> None:
        K, L = len(self.experts), len(self._leads)
        self._E = np.zeros((K, L))  # running max |r|
        self._V = np.zeros((K, L))  # sum of r^2
        self._Rreg = np.zeros((K, L))  # BOA: sum of r - eta r^2
        self._R = np.zeros((K, L))  # sum of r
        self._score_state()

    def _score_state(self, eta: FloatArray | None = None) -> None:
        """The unnormalised log weights (BOA) or weights (ML-Poly) of the state, (K, L);
        `eta` is BOA's rates when the caller has them."""
        V = self._V
        informed = V > 0
        if self.method == "boa":
            if eta is None:
                eta = self._rates()
            # an expert without any regret yet takes the largest informed rate
            fill = np.where(informed, eta, 0.0).max(axis=0)
            eta = np.where(informed, eta, np.where(fill > 0, fill, 1.0))
            self._lw = self._log_prior[:, None] + np.log(eta) + eta * self._Rreg
        else:  # ML-Poly: eta = 1 / V
            self._lw = np.where(informed, np.maximum(self._R, 0.0) / np.maximum(V, _TINY), 0.0)

    def _rates(self) -> FloatArray:
        """BOA's rates min(1 / (2 E), sqrt(log K / V)) (huge where E = V = 0)."""
        K = len(self.experts)
        out: FloatArray = np.minimum(
            0.5 / np.maximum(self._E, _TINY), np.sqrt(np.log(K) / np.maximum(self._V, _TINY))
        )
        return out

    def clear_regret(self) -> None:
        """Forget the accumulated regret report (:meth:`regret`); weights are unchanged."""
        K, L = len(self.experts), len(self._leads)
        self._lin = np.zeros((K, L))
        self._loss_agg = np.zeros((K, L))
        self._loss_exp = np.zeros((K, L))
        self._rounds = np.zeros((K, L), dtype=np.int64)

    def regret(self) -> Regret:
        """The regret report since construction (or :meth:`clear_regret`), all trials."""
        return Regret(
            self._loss_agg - self._loss_exp,
            self._lin.copy(),
            self._loss_agg.copy(),
            self._loss_exp.copy(),
            self._rounds.copy(),
        )

    def _weights(self, awake: np.ndarray) -> FloatArray:
        """Weights (K, L) normalised over the awake experts (0 for the others)."""
        K = awake.shape[0]
        if K == 1 or not awake.any():
            return np.repeat(awake[:, None].astype(float), len(self._leads), axis=1)
        if self.method == "boa":
            lw = self._lw if awake.all() else np.where(awake[:, None], self._lw, -np.inf)
            W = np.exp(lw - lw.max(axis=0))
        else:
            W = self._lw * awake[:, None]
            none = W.sum(axis=0) <= 0  # no positive regret yet: the prior
            if none.any():
                W[:, none] = (self.prior * awake)[:, None]
        out: FloatArray = W / W.sum(axis=0)
        return out

    @property
    def weights(self) -> FloatArray:
        """Current weights, shape (n_experts, n_leads), over the experts awake now."""
        if self._cur is not None and self._cur[0] == self.k:
            return self._cur[4].copy()
        return self._weights(np.array([e.ready for e in self.experts]))

    @property
    def weight_history(self) -> tuple[np.ndarray, FloatArray]:
        """``(times, weights)`` of the current trial, shapes (T,) and (T, n_experts,
        n_leads), recorded when ``record_weights`` is True (empty otherwise)."""
        K, L = len(self.experts), len(self._leads)
        if not self._history:
            return np.zeros(0, dtype=np.int64), np.zeros((0, K, L))
        times = np.array([t for t, _ in self._history], dtype=np.int64)
        return times, np.array([w for _, w in self._history])

    # ------------------------------------------------------------------ hooks
    def _start(self) -> None:
        for e in self.experts:
            e.causal = self.causal
            e.start(self._label)
        if self.reset == "trial":
            self._clear_weights()
        elif self.reset == "label" and self._label != self._stats_label:
            if self._stats_label is not None:  # file the last label's, take this one's
                self._by_label[self._stats_label] = (self._E, self._V, self._Rreg, self._R)
            kept = self._by_label.get(self._label)
            if kept is None:
                self._clear_weights()
            else:
                E, V, Rreg, R = kept
                self._E, self._V, self._Rreg, self._R = E.copy(), V.copy(), Rreg.copy(), R.copy()
                self._score_state()
            self._stats_label = self._label
        self._stamp[:] = -1
        self._cur = None
        self._issued = -1
        self._history = []

    def _push(self, p: FloatArray | None) -> None:
        """p(k) (validated; None: missing) to every expert, then to the aggregate."""
        for e in self.experts:  # validated once, here: each expert gets its own copy
            e.causal = self.causal
            e._observe_validated(p)
        super()._push(p)

    def _observed(self) -> None:
        k = self.k
        if self._seen[k]:
            self._score(k, self._hist[k])
        self._make(k)
        if self.record_weights and self._cur is not None and self._cur[3].any():
            self._history.append((k, self._cur[4].copy()))

    def _score(self, k: int, p: FloatArray) -> None:
        """Score every lead's forecasts of p(k) and update the weights."""
        slot, ok = due(k, self._lead_arr, self._stamp)
        if not ok.any():
            return
        ea = self._agg[slot, self._lead_idx] - p  # (L, 3) the aggregate's errors
        ex = self._mu[slot, :, self._lead_idx] - p  # (L, K, 3) the experts'
        aw = (self._awake[slot] & ok[:, None]).T  # (K, L) scored
        la = np.einsum("ld,ld->l", ea, ea)  # (L,)
        le = np.einsum("lkd,lkd->kl", ex, ex)  # (K, L)
        # linearized: r = g . (y - y_i) with g = 2 (y - p), y - y_i = ea - ex
        lin = np.where(aw, 2.0 * (la - np.einsum("ld,lkd->kl", ea, ex)), 0.0)
        r = np.where(aw, la - le, 0.0) if self.loss == "squared" else lin  # or l(y) - l(y_i)
        np.maximum(self._E, np.abs(r), out=self._E)
        self._V += r * r
        self._R += r
        if self.method == "boa":
            eta = self._rates()
            self._Rreg += r - eta * r * r  # 0 where r = 0 (eta is finite)
            self._score_state(eta)
        else:
            self._score_state()
        # the report: losses on the squared loss itself
        self._lin += lin
        self._loss_agg += np.where(aw, la, 0.0)
        self._loss_exp += np.where(aw, le, 0.0)
        self._rounds += aw

    def _make(self, k: int) -> None:
        """The experts' forecasts at time k, kept to mix now and to score later."""
        K, L = len(self.experts), len(self._leads)
        awake = np.array([e.ready for e in self.experts])
        mus = np.full((K, 3 * L), np.nan)
        covs = np.full((K, 3 * L, 3 * L), np.nan)
        for i, e in enumerate(self.experts):
            if awake[i]:
                mus[i], covs[i] = e.forecast()
        W = self._weights(awake)
        slot = k % self._depth
        self._mu[slot] = mus.reshape(K, L, 3)
        self._awake[slot] = awake
        wr = np.repeat(W, 3, axis=1)
        self._agg[slot] = (wr * np.where(awake[:, None], mus, 0.0)).sum(axis=0).reshape(L, 3)
        self._stamp[slot] = k if awake.any() else -1
        self._cur = (k, mus, covs, awake, W)

    def _adapt(self, past: FloatArray, target: FloatArray) -> None:
        for e in self.experts:
            e.adapt(past[-e.n_past :], target)
        if self._cur is not None and self._cur[0] == self.k:
            slot = self.k % self._depth
            kept = (self._mu[slot].copy(), self._awake[slot].copy(), self._agg[slot].copy())
            stamp = int(self._stamp[slot])
            self._make(self.k)
            if self._issued == self.k:  # score what was issued, not the adapted forecast
                self._mu[slot], self._awake[slot], self._agg[slot] = kept
                self._stamp[slot] = stamp

    # ------------------------------------------------------------------ forecast
    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        if self._cur is None or self._cur[0] != self.k:
            self._make(self.k)
        if self._cur is None:  # pragma: no cover - set by _make
            raise RuntimeError("no forecast was made at the current time")
        _, mus, covs, awake, W = self._cur
        self._issued = self.k
        if awake.all():
            return mixture_moments(mus, covs, W)
        return mixture_moments(mus[awake], covs[awake], W[awake])

    def fit(self, train: Any) -> AggregatePredictor:
        """Nothing to fit: the experts come fitted."""
        return self

    def __repr__(self) -> str:
        names = [e.name for e in self.experts]
        return (
            f"AggregatePredictor(name={self.name!r}, method={self.method!r}, "
            f"loss={self.loss!r}, experts={names})"
        )


def due(k: int, leads: np.ndarray, stamp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slots of a ring of forecasts (``stamp[slot]`` the time each was made) that hold
    the lead-l forecasts of p(k), made at ``k - leads[l]``, and whether each exists."""
    t = k - leads
    slot = t % stamp.shape[0]
    ok: np.ndarray = (t >= 0) & (stamp[slot] == t)
    return slot, ok


def mixture_moments(
    mus: FloatArray, covs: FloatArray, W: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Moment match of a mixture with per-lead weights ``W`` (n, L) of forecasts ``mus``
    (n, 3L) and ``covs`` (n, 3L, 3L); the cross-lead blocks use ``sqrt(w_h w_l)``."""
    wr = np.repeat(W, 3, axis=1)
    mean = (wr * mus).sum(axis=0)
    d = mus - mean
    r = np.sqrt(wr)
    S = covs + d[:, :, None] * d[:, None, :]
    cov = (r[:, :, None] * S * r[:, None, :]).sum(axis=0)
    out: FloatArray = 0.5 * (cov + cov.T)
    return mean, out


def _prior(prior: Any, K: int) -> FloatArray:
    if prior is None:
        return np.full(K, 1.0 / K)
    try:
        p = np.array(prior, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"prior must be a numeric array of shape ({K},)") from exc
    if p.shape != (K,):
        raise ValueError(f"prior must have shape ({K},), got shape {p.shape}")
    if not (np.isfinite(p).all() and (p > 0).all()):
        raise ValueError(f"prior must be positive and finite, got {p.tolist()}")
    out: FloatArray = p / p.sum()
    return out
