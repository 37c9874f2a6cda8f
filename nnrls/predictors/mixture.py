r"""An online mixture of predictors, weighted by how well each has forecast so far.

Every component forecasts a density (the semi-adaptable network's comes from its MSEE).
When position :math:`p(k)` arrives, each component's earlier forecast of it for horizon
h (made at time :math:`k-h`) is scored by its log density, and the component's log
weight for that horizon is forgotten exponentially,

.. math::

    \ell_{i,h} \leftarrow \beta\,\ell_{i,h} + \log \mathcal N\big(p(k);\,
    \mu_{i,h}(k-h),\, C_{i,hh}(k-h)\big), \qquad
    w_{i,h} = \frac{e^{\ell_{i,h}}}{\sum_j e^{\ell_{j,h}}} .

The forecast is the mixture's moment match, per horizon,
:math:`\mu_h = \sum_i w_{i,h}\mu_{i,h}` and
:math:`C_{hh} = \sum_i w_{i,h}\,(C_{i,hh} + d_{i,h} d_{i,h}^T)`,
:math:`d_{i,h} = \mu_{i,h} - \mu_h`; the cross-horizon blocks are
:math:`C_{hl} = \sum_i \sqrt{w_{i,h} w_{i,l}}\,(C_{i,hl} + d_{i,h} d_{i,l}^T)`, a sum of
congruences of positive semi-definite matrices, so C is positive semi-definite too.
Weights start equal at each trial.

With ``online_calibration`` (a step size :math:`\eta`), the mixture also scores its own
forecasts: when p(k) arrives, the horizon-h forecast made at k - h gives a squared
Mahalanobis distance :math:`d^2`, and that horizon's covariance scale follows

.. math:: s_h \leftarrow s_h \exp\big(\eta\,(\mathbb 1[d^2 > \chi^2_3(0.95)] - 0.05)\big),

a stochastic approximation whose fixed point is 95 % coverage (it persists across
trials, as a calibration does).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._validation import FloatArray, check_range
from ..gaussian import chi2_quantile, log_pdf_batch
from .base import Predictor

__all__ = ["MixturePredictor"]


class MixturePredictor(Predictor):
    """A mixture of predictors weighted by their forgotten predictive likelihoods.

    Parameters
    ----------
    components : sequence of Predictor
        Fitted predictors with the same horizon M (and the same action labels). They are
        copied: the mixture owns its components.
    forgetting : float, default 0.95
        :math:`\\beta` in (0, 1]: the memory of the weights, about
        :math:`1 / (1 - \\beta)` frames.
    name : str, optional

    Examples
    --------
    >>> from nnrls.predictors import ConstantVelocityPredictor, KalmanPredictor
    >>> mix = MixturePredictor([ConstantVelocityPredictor(cov=1e-4), KalmanPredictor("cv")])
    >>> t = np.arange(30)[:, None] * 0.01
    >>> res = mix.run_trial(np.hstack([t, np.sin(t), 0 * t]), label=1)
    >>> res.means.shape, bool(np.isfinite(res.covs).all())
    ((25, 9), True)
    """

    name = "mixture"
    imputes = False  # the components widen their own forecasts across gaps
    _forecast_state = ("_raw",)

    def __init__(
        self,
        components: Sequence[Predictor],
        *,
        forgetting: float = 0.95,
        online_calibration: float | None = None,
        name: str | None = None,
    ) -> None:
        comps = list(components)
        if len(comps) < 2 or not all(isinstance(c, Predictor) for c in comps):
            raise TypeError("components must be a sequence of at least two Predictors")
        leads = comps[0].leads
        if any(c.leads != leads for c in comps):
            raise ValueError(
                "components must share the horizon (lead times), got "
                f"{[list(c.leads) for c in comps]}"
            )
        N = max(c.n_past for c in comps)
        super().__init__(N, leads)
        M = self.n_leads
        self.components = [copy.deepcopy(c) for c in comps]
        self.forgetting = check_range("forgetting", forgetting, 0.0, 1.0, low_open=True)
        self.adaptive = any(c.adaptive for c in self.components)
        self.min_history = max(
            (c.min_history if c.min_history is not None else c.n_past) for c in self.components
        )
        if name is not None:
            self.name = name
        self._loglik = np.zeros((len(self.components), M))
        self._made: dict[int, list[tuple[FloatArray, FloatArray] | None]] = {}
        self.online_calibration = (
            None
            if online_calibration is None
            else check_range("online_calibration", online_calibration, 0.0, 1.0)
        )
        #: the online covariance scale per horizon (1 until forecasts are scored)
        self.online_scale = np.ones(M)
        self._own: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._raw: tuple[int, FloatArray, FloatArray] | None = None

    @property
    def weights(self) -> FloatArray:
        """Current weights, shape (n_components, M): one column per horizon."""
        ll = self._loglik - self._loglik.max(axis=0, keepdims=True)
        w = np.exp(ll)
        out: FloatArray = w / w.sum(axis=0, keepdims=True)
        return out

    # ------------------------------------------------------------------ hooks
    def _start(self) -> None:
        for c in self.components:
            c.causal = self.causal
            c.start(self._label)
        self._loglik = np.zeros((len(self.components), self.n_leads))
        self._made = {}
        self._own = {}
        self._raw = None

    def _push(self, p: FloatArray | None) -> None:
        """p(k) (validated; None: missing) to every component, then to the mixture."""
        for c in self.components:
            c.causal = self.causal
            c.observe(p)
        super()._push(p)

    def _observed(self) -> None:
        k = self.k
        if self._seen[k]:
            p = self._hist[k]
            # score each component's earlier forecasts of p(k), horizon h made at k - h
            for li, h in enumerate(self.leads):
                made = self._made.get(k - h)
                if made is None:
                    continue
                sl = slice(3 * li, 3 * li + 3)
                for i, fc in enumerate(made):
                    if fc is None:
                        continue
                    mu, C = fc
                    ll = log_pdf_batch((p - mu[sl])[None, :], C[None, sl, sl]).log_pdf[0]
                    self._loglik[i, li] = self.forgetting * self._loglik[i, li] + (
                        ll if np.isfinite(ll) else -1e6
                    )
                own = self._own.get(k - h)
                if self.online_calibration is not None and own is not None:
                    d2 = log_pdf_batch((p - own[0][sl])[None, :], own[1][None, sl, sl]).maha2[0]
                    miss = float(not d2 <= chi2_quantile(0.95, 3)) - 0.05
                    s = self.online_scale[li] * np.exp(self.online_calibration * miss)
                    self.online_scale[li] = float(np.clip(s, 1e-3, 1e3))
        self._made.pop(k - self.horizon, None)
        self._own.pop(k - self.horizon, None)
        # every component's forecast now, kept to score later and to mix now
        self._made[k] = [c.forecast() if c.ready else None for c in self.components]
        self._raw = None
        if self.online_calibration is not None and all(m is not None for m in self._made[k]):
            self._own[k] = self.forecast()

    def _adapt(self, past: FloatArray, target: FloatArray) -> None:
        for c in self.components:
            c.adapt(past, target)
        if self._made.get(self.k) is not None:  # the forecasts now, after the adaptation
            self._made[self.k] = [c.forecast() if c.ready else None for c in self.components]
        self._raw = None

    # ------------------------------------------------------------------ forecast
    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        if self._raw is None or self._raw[0] != self.k:
            mean, cov = self._moments()
            self._raw = (self.k, mean, cov)
        _, mean, cov = self._raw
        if self.online_calibration is not None:
            r = np.repeat(np.sqrt(self.online_scale), 3)
            cov = cov * r[:, None] * r[None, :]
        return mean.copy(), cov.copy()

    def _moments(self) -> tuple[FloatArray, FloatArray]:
        """The moment match of the components' forecasts at the current time."""
        made = self._made.get(self.k)
        if made is None or any(m is None for m in made):
            made = [c.forecast() for c in self.components]
        fcs = [m for m in made if m is not None]
        W = self.weights
        M = self.n_leads
        wr = np.repeat(W, 3, axis=1)  # (n, 3M): each horizon's weight on its 3 rows
        mus = np.array([m for m, _ in fcs])
        mean = (wr * mus).sum(axis=0)
        cov = np.zeros((3 * M, 3 * M))
        for i, (mu, C) in enumerate(fcs):
            d = mu - mean
            r = np.sqrt(wr[i])
            cov += r[:, None] * (C + np.outer(d, d)) * r[None, :]
        return mean, 0.5 * (cov + cov.T)

    def fit(self, train: Any) -> MixturePredictor:
        """Nothing to fit: the components come fitted."""
        return self
