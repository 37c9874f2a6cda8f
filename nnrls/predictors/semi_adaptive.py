r"""The semi-adaptable network: a frozen feature map with an RLS-PAA last layer.

.. math::

    \hat x(k+1|k) = \theta_k\,\phi(s_k) + c(s_k), \qquad
    X_{xx}(k+1|k) = \Phi_k X_{\tilde\theta\tilde\theta}(k) \Phi_k^T + W .

Modes
-----
``joint`` (the paper)
    One :class:`~nnrls.filters.RLSPAAFilter` for all 3L outputs (lead times
    :math:`h_1..h_L`; the paper's 1..M). Causally, the pair :math:`(s_j, x(j))` is used
    once its whole target is known, at time :math:`j + h_L`.
``per_horizon``
    One filter (and gain) per lead time h, each adapted with :math:`p(j+h)` as soon as it
    exists, at time j + h. The forecast covariance is block diagonal (cross-lead terms
    are not modelled).

Measurement noise
-----------------
``var_w`` fixed (the paper; default: the offline network's residual covariance on the
training windows, see :meth:`SemiAdaptivePredictor.fit`), or ``noise="adaptive"``:
covariance matching (Mehra, 1972) with exponential forgetting ``noise_forgetting``,
:math:`\hat W = \mathrm{psd}(\overline{y y^T} - \overline{\Phi X \Phi^T})`, per horizon.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from .._validation import FloatArray, as_covariance, check_choice, check_range
from ..data.windows import Leads, lead_frames
from ..features import AffineFeatureMap, FeatureMap
from ..filters import RLSPAAConfig, RLSPAAFilter
from ..gaussian import psd_floor
from .base import Predictor, network_dims, residual_covariance, training_windows

__all__ = ["AdaptiveLinearPredictor", "SemiAdaptivePredictor"]

Mode = Literal["joint", "per_horizon"]


class SemiAdaptivePredictor(Predictor):
    """A feature map with its last layer adapted online by RLS-PAA, with MSEE.

    Parameters
    ----------
    feature_map : FeatureMap
        Frozen features and the offline last layer (``initial_theta``). It fixes N and
        M (its ``n_past`` and ``horizon``).
    n_past, horizon : int, optional
        Checked against the network's, if given.
    mode : {"joint", "per_horizon"}
    config : RLSPAAConfig, optional
        Options of the filters (:class:`~nnrls.filters.RLSPAAConfig`; the paper's by
        default: lam1 0.998, lam2 1, F0 1000, window 10). Its ``var_w`` is not used: W
        is the predictor's (below).
    F0 : float, array_like or "prior", optional
        Replaces ``config.F0``; ``"prior"`` derives the gain from the training features in
        :meth:`fit`.
    var_w : float or array_like, optional
        Fixed noise W (3M x 3M). Default: set by :meth:`fit` from the training residuals.
    noise : {"fixed", "adaptive"}
        Keep W fixed, or estimate it online by covariance matching.
    noise_forgetting : float
        Forgetting factor of the online noise estimate.
    reset : {"trial", "keep"}
        Reset theta, F and the MSEE to their initial values at each trial, or keep
        adapting across trials.
    **options
        Other fields of :class:`~nnrls.filters.RLSPAAConfig` (``lam1``, ``anti_windup``,
        ...), replacing those of `config`.

    Examples
    --------
    >>> fm = AffineFeatureMap(11, 9, append_one=False)
    >>> pred = SemiAdaptivePredictor(fm, var_w=1e-4, F0=10.0)
    >>> t = np.arange(20)[:, None] * 0.01
    >>> res = pred.run_trial(np.hstack([t, 2 * t, 0 * t]), label=1)
    >>> res.means.shape, res.covs.shape
    ((15, 9), (15, 9, 9))
    """

    name = "rls-paa"
    adaptive = True

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {
        "mode": ("joint", "per_horizon"),
        "noise": ("fixed", "adaptive"),
        "reset": ("trial", "keep"),
    }

    def __init__(
        self,
        feature_map: FeatureMap,
        *,
        n_past: int | None = None,
        horizon: Leads | None = None,
        mode: Mode = "joint",
        config: RLSPAAConfig | None = None,
        F0: Any = None,
        var_w: Any = None,
        noise: Literal["fixed", "adaptive"] = "fixed",
        noise_forgetting: float = 0.98,
        noise_floor: float = 1e-8,
        reset: Literal["trial", "keep"] = "trial",
        name: str | None = None,
        **options: Any,
    ) -> None:
        if not isinstance(feature_map, FeatureMap):
            raise TypeError(
                "feature_map must be a FeatureMap (an MLPFeatureMap, as nnrls.training.train "
                f"returns), got {type(feature_map).__name__}"
            )
        N, leads = network_dims(feature_map, n_past, horizon)
        super().__init__(N, leads)
        M = self.n_leads
        for key, value in (("mode", mode), ("noise", noise), ("reset", reset)):
            check_choice(key, value, self._choices[key])
        self.feature_map = feature_map
        self.mode: Mode = mode
        self.noise = noise
        self.noise_forgetting = check_range("noise_forgetting", noise_forgetting, 0.0, 1.0)
        self.noise_floor = check_range("noise_floor", noise_floor, 0.0, np.inf, high_open=True)
        self.reset = reset
        self._F0_rule = F0 if isinstance(F0, str) else None
        if self._F0_rule not in (None, "prior"):
            raise ValueError(f"F0 must be a gain or 'prior', got {F0!r}")
        if F0 is not None and self._F0_rule is None:
            options["F0"] = F0
        self.config = RLSPAAConfig.build(config, **options)
        as_covariance("F0", self.config.F0, feature_map.n_features, definite=True)  # now
        if name is not None:
            self.name = name
        self.W0: FloatArray | None = (
            None if var_w is None else as_covariance("var_w", var_w, 3 * M)
        )
        self.filters: list[RLSPAAFilter] = []
        self._pending: dict[int, tuple[FloatArray, FloatArray]] = {}
        if self.W0 is not None:
            self._new_filters()

    # ------------------------------------------------------------------ set-up
    def fit(self, train: Any) -> SemiAdaptivePredictor:
        r"""Set W to the offline network's residual covariance on the training windows.

        With ``F0="prior"`` also set the initial gain from the training features,
        :math:`F_0 = n (1-\lambda_1) (\Phi^T\Phi + \epsilon I)^{-1}`: the offline data's
        information discounted to the forgetting memory :math:`1/(1-\lambda_1)` samples
        (n training windows; with :math:`\lambda_1 = 1`, all of it).
        """
        return self._fit_windows(*training_windows(train, self.n_past, self.leads))

    def _fit_windows(self, S: FloatArray, X: FloatArray) -> SemiAdaptivePredictor:
        fm = self.feature_map
        Phi = fm.phi(S)
        self.W0 = residual_covariance(X - (Phi @ fm.initial_theta().T + fm.offset(S)))
        if self._F0_rule == "prior":
            G = Phi.T @ Phi
            n = G.shape[0]
            eps = 1e-6 * float(np.trace(G)) / n
            lam1 = self.config.lam1
            kappa = len(Phi) * (1.0 - lam1) if lam1 < 1.0 else 1.0
            F0 = kappa * np.linalg.inv(G + eps * np.eye(n))
            self.config = self.config.replace(F0=0.5 * (F0 + F0.T))
        self._new_filters()
        return self

    def _blocks(self) -> list[slice]:
        if self.mode == "joint":
            return [slice(0, 3 * self.n_leads)]
        return [slice(3 * h, 3 * h + 3) for h in range(self.n_leads)]

    def _new_filters(self) -> None:
        if self.W0 is None:
            raise ValueError("var_w is not set: pass var_w= or call fit(train) first")
        theta0 = self.feature_map.initial_theta()
        n = self.feature_map.n_features
        self.filters = [
            RLSPAAFilter(
                n,
                sl.stop - sl.start,
                theta=theta0[sl],
                config=self.config.replace(var_w=self.W0[sl, sl]),
            )
            for sl in self._blocks()
        ]
        self._yy: list[FloatArray] = [np.array(f.W) for f in self.filters]
        self._hh: list[FloatArray] = [np.zeros(f.W.shape) for f in self.filters]

    def _start(self) -> None:
        if not self.filters or self.reset == "trial":
            self._new_filters()
        self._pending = {}

    # ------------------------------------------------------------------ adaptation
    def _features(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self.feature_map.phi(s), self.feature_map.offset(s)

    def _update(self, i: int, z: FloatArray, phi: FloatArray) -> None:
        f = self.filters[i]
        f.step(z, phi)  # predict, then update (one call: the compiled backend fuses it)
        if self.noise == "adaptive" and f.y is not None and f.S is not None:
            b = self.noise_forgetting
            self._yy[i] = b * self._yy[i] + (1 - b) * np.outer(f.y, f.y)
            self._hh[i] = b * self._hh[i] + (1 - b) * (f.S - f.W)
            est = self._yy[i] - self._hh[i]
            # per horizon: in joint mode W keeps only the 3 x 3 diagonal blocks
            joint = self.mode == "joint"
            f.W = self._blockwise_psd(est) if joint else psd_floor(est, self.noise_floor)

    def _blockwise_psd(self, est: FloatArray) -> FloatArray:
        out = np.zeros_like(est)
        for h in range(self.n_leads):
            sl = slice(3 * h, 3 * h + 3)
            out[sl, sl] = psd_floor(est[sl, sl], self.noise_floor)
        return out

    def _observed(self) -> None:
        if not self.causal:
            return
        k = self.k
        M = self.horizon
        # the window that ends at k is remembered now, whether or not a forecast is
        # asked for, so that adaptation follows the observations at any forecast rate;
        # a window or a target that touches a missing frame is never learnt from
        if len(self._hist) >= self.n_past and self.frames_seen(k - self.n_past + 1, k):
            self._pending[k] = self._features(self.window())
        if self.mode == "joint":
            j = k - M
            if j in self._pending:
                phi, off = self._pending.pop(j)
                if all(self._seen[j + h] for h in self.leads):
                    target = np.concatenate([self._hist[j + h] for h in self.leads])
                    self._update(0, target - off, phi)
        else:
            if self._seen[k]:
                for i, h in enumerate(self.leads):
                    j = k - h
                    if j in self._pending:
                        phi, off = self._pending[j]
                        self._update(i, self._hist[k] - off[3 * i : 3 * i + 3], phi)
            self._pending.pop(k - M, None)

    def _adapt(self, past: FloatArray, target: FloatArray) -> None:
        phi, off = self._features(self.window(past))
        for i, sl in enumerate(self._blocks()):
            self._update(i, target[sl] - off[sl], phi)

    # ------------------------------------------------------------------ forecast
    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        cached = self._pending.get(self.k) if self.causal else None
        phi, off = cached if cached is not None else self._features(self.window())
        m = 3 * self.n_leads
        mean = np.empty(m)
        cov = np.zeros((m, m))
        for f, sl in zip(self.filters, self._blocks(), strict=True):
            mu, C = f.predict_measurement(phi)
            mean[sl] = mu + off[sl]
            cov[sl, sl] = C
        return mean, cov


class AdaptiveLinearPredictor(SemiAdaptivePredictor):
    """RLS-PAA on the raw input :math:`s_k` (no network): what the features add.

    The feature map is :class:`~nnrls.features.AffineFeatureMap` (``s_k`` already ends
    in 1). :meth:`fit` first fits its theta by least squares on the training windows
    (the linear model's offline training), then sets W from its residuals.
    """

    name = "rls-linear"

    def __init__(self, *, n_past: int = 3, horizon: Leads = 3, **kwargs: Any) -> None:
        leads = lead_frames(horizon)
        fm = AffineFeatureMap(
            3 * n_past + 2, 3 * len(leads), append_one=False, n_past=n_past, lead_times=leads
        )
        super().__init__(fm, **kwargs)

    def fit(self, train: Any) -> AdaptiveLinearPredictor:
        S, X = training_windows(train, self.n_past, self.leads)
        fm = self.feature_map
        if isinstance(fm, AffineFeatureMap):
            fm.fit(S, X)
        self._fit_windows(S, X)
        return self
