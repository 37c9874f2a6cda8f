r"""Adapting more than the last layer: MEKF, online SGD and online Adam predictors.

The network's input pre-processing (its parameterization and normalisation) stays
frozen; the last `adapt` layers of its MLP are adapted online, under the same causal
protocol as :class:`~nnrls.predictors.SemiAdaptivePredictor`: the pair
:math:`(s_j, x(j+1))` is learnt from at time j + M, once its whole target is known
(linearised, or differentiated, at the current parameters).

:class:`MEKFPredictor`
    :class:`~nnrls.filters.mekf.MEKFFilter` (P0 relative to the data, see
    :meth:`MEKFPredictor.fit`); the forecast covariance is the linearised
    :math:`H P H^T + R`, R the offline network's residual covariance.
:class:`OnlineGradientPredictor`
    One gradient step a pair on the loss :math:`\tfrac12 e^T R^{-1} e` (the error
    whitened by the residual covariance, so that one learning rate serves every data
    set's units), plain SGD or Adam (Kingma and Ba, 2015); the forecast covariance is R
    (a gradient step gives no uncertainty).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from .._validation import FloatArray, check_choice, check_range
from ..features import MLPFeatureMap
from ..filters.mekf import MEKFFilter, jacobian
from .base import Predictor, network_dims, residual_covariance, training_windows

__all__ = ["MEKFPredictor", "OnlineGradientPredictor"]


def _layers(net: MLPFeatureMap) -> list[tuple[FloatArray, FloatArray]]:
    return [*net.hidden, net.last]


class _OnlineNetwork(Predictor):
    """What both share: the frozen pre-processing and the causal bookkeeping."""

    adaptive = True

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {"reset": ("trial", "keep")}

    def __init__(self, feature_map: MLPFeatureMap, *, adapt: int | str, reset: str) -> None:
        if not isinstance(feature_map, MLPFeatureMap):
            raise TypeError(
                f"feature_map must be an MLPFeatureMap, got {type(feature_map).__name__}"
            )
        n_layers = len(feature_map.hidden) + 1
        ok = adapt == "all" or (
            isinstance(adapt, int) and not isinstance(adapt, bool) and 1 <= adapt <= n_layers
        )
        if not ok:
            raise ValueError(f"adapt must be 'all' or an int in 1..{n_layers}, got {adapt!r}")
        N, M = network_dims(feature_map, None, None)
        super().__init__(N, M)
        check_choice("reset", reset, self._choices["reset"])
        self.feature_map = feature_map
        self.adapted_layers = adapt
        self.reset = reset
        self.R: FloatArray | None = None
        self._pending: dict[int, tuple[FloatArray, FloatArray]] = {}
        scale = feature_map.output_scale
        self._scale = np.ones(feature_map.n_outputs) if scale is None else np.asarray(scale)

    def _inputs(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The first layer's input h (pre-processed window) and the offset c(s)."""
        fm = self.feature_map
        return fm.network_input(s), fm.offset(s)

    def _noise(self) -> FloatArray:
        if self.R is None:
            raise ValueError("R is not set: call fit(train) first")
        return self.R

    def _fit_windows(self, train: Any) -> tuple[FloatArray, FloatArray]:
        if isinstance(train, str | bytes) or not hasattr(train, "__iter__"):
            raise TypeError("train must be training trajectories (a TrajectorySet)")
        trials = list(train)
        if not trials:
            raise ValueError("train must hold at least one training trajectory")
        S, X = training_windows(trials, self.n_past, self.leads)
        self.R = residual_covariance(X - self.feature_map.forward(S))
        return S, X

    def _unit(self, S: FloatArray, max_windows: int = 2000) -> float:
        r""":math:`\bar r / \overline{\|H_i\|^2}`: the mean residual variance over the mean
        squared norm of a Jacobian row, on (at most `max_windows`, evenly spaced)
        training windows. A gain or learning rate times this is in the data's units."""
        probe = self._network()
        rows = S[np.linspace(0, len(S) - 1, min(len(S), max_windows)).astype(int)]
        norms = [np.mean(np.sum(jacobian(probe.consts, probe.x, self._inputs(s)[0])[1] ** 2,
                                axis=1)) for s in rows]  # fmt: skip
        R = self._noise()
        return float(np.trace(R)) / float(R.shape[0]) / float(np.mean(norms))

    def _network(self, **options: Any) -> MEKFFilter:
        """The network as a filter (its Jacobian; the last layer in output units)."""
        fm = self.feature_map
        return MEKFFilter(_layers(fm), fm.activation, adapt=self.adapted_layers,
                          R=self._noise(), output_scale=self._scale, **options)  # fmt: skip

    def _learn(self, h: FloatArray, target: FloatArray) -> None: ...

    def _new(self) -> None: ...

    def _start(self) -> None:
        self._noise()
        if self.reset == "trial" or not getattr(self, "_ready", False):
            self._new()
            self._ready = True
        self._pending = {}

    def _observed(self) -> None:
        if not self.causal:
            return
        k, M = self.k, self.horizon
        if len(self._hist) >= self.n_past and self.frames_seen(k - self.n_past + 1, k):
            self._pending[k] = self._inputs(self.window())
        j = k - M
        if j in self._pending:
            h, off = self._pending.pop(j)
            if all(self._seen[j + d] for d in self.leads):
                self._learn(h, np.concatenate([self._hist[j + d] for d in self.leads]) - off)

    def _adapt(self, past: FloatArray, target: FloatArray) -> None:
        h, off = self._inputs(self.window(past))
        self._learn(h, target - off)

    def _current(self) -> tuple[FloatArray, FloatArray]:
        cached = self._pending.get(self.k) if self.causal else None
        return cached if cached is not None else self._inputs(self.window())


class MEKFPredictor(_OnlineNetwork):
    r"""MEKF on the last `adapt` layers of a network (see the module).

    Parameters
    ----------
    feature_map : MLPFeatureMap
    adapt : int or "all"
        Layers adapted, from the last.
    gain : float
        P0 relative to the data: :math:`P_0 = g\\,\bar r / \\overline{\\|H_i\\|^2}` (set by
        :meth:`fit`; :math:`\bar r` the mean residual variance, :math:`\\|H_i\\|^2` the
        squared norm of a Jacobian row over the training windows), the analogue of the
        RLS-PAA gain of :mod:`nnrls.evaluation.selection`.
    reset : {"trial", "keep"}
    **options
        Of :class:`~nnrls.filters.mekf.MEKFFilter` (``lam``, ``blocks``, ``mu_v``,
        ``mu_p``, ``multi_epoch``, ``anti_windup``, ...).
    """

    name = "mekf"

    def __init__(
        self,
        feature_map: MLPFeatureMap,
        *,
        adapt: int | str = 2,
        gain: float = 0.1,
        reset: Literal["trial", "keep"] = "trial",
        name: str | None = None,
        **options: Any,
    ) -> None:
        super().__init__(feature_map, adapt=adapt, reset=reset)
        self.gain = check_range("gain", gain, 0.0, np.inf, low_open=True, high_open=True)
        self.options = {"on_divergence": "reset", **options}
        fm = feature_map  # the filter's options, checked now
        MEKFFilter(_layers(fm), fm.activation, adapt=adapt, **self.options)
        self.P0: float | None = None
        self.filter: MEKFFilter | None = None
        if name is not None:
            self.name = name

    def fit(self, train: Any, max_windows: int = 2000) -> MEKFPredictor:
        """R from the training residuals; P0 from the Jacobians of the training windows
        (:meth:`_unit`)."""
        S, _ = self._fit_windows(train)
        self.P0 = self.gain * self._unit(S, max_windows)
        self.filter = None
        self._ready = False
        return self

    def _network(self, **options: Any) -> MEKFFilter:
        r"""The network as a filter with its last layer in whitened output units: with
        :math:`R = L L^T`, the output is :math:`L z` and the last layer's rows give
        :math:`z = L^{-1} y`. The EKF is the same; its node-decoupled blocks are exact on
        the last layer (the whitened outputs' noises are independent), where in output
        units the correlated residuals of the horizons would be ignored."""
        fm = self.feature_map
        layers = _layers(fm)
        L = np.linalg.cholesky(self._noise())
        W, b = layers[-1]
        A = np.column_stack([W.T, b]) * self._scale[:, None]  # output units
        Az = np.linalg.solve(L, A)
        layers[-1] = (Az[:, :-1].T, Az[:, -1])
        return MEKFFilter(layers, fm.activation, adapt=self.adapted_layers, R=self._noise(),
                          output_matrix=L, **options)  # fmt: skip

    def _make(self, P0: float) -> MEKFFilter:
        return self._network(P0=P0, **self.options)

    def _new(self) -> None:
        if self.P0 is None:
            raise ValueError("P0 is not set: call fit(train) first")
        self.filter = self._make(self.P0)

    def _learn(self, h: FloatArray, target: FloatArray) -> None:
        if self.filter is not None:
            self.filter.step(target, h)

    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        if self.filter is None:  # pragma: no cover - set by _start
            raise ValueError("call start() first")
        h, off = self._current()
        mean, cov = self.filter.predict_measurement(h)
        return mean + off, cov


class OnlineGradientPredictor(_OnlineNetwork):
    r"""Online SGD or Adam on the last `adapt` layers (see the module).

    Parameters
    ----------
    feature_map : MLPFeatureMap
    optimizer : {"sgd", "adam"}
    lr : float
        Learning rate. For SGD relative to the data: the step is ``lr`` times
        :math:`\bar r / \\overline{\\|H_i\\|^2}` (set by :meth:`fit`) times the gradient,
        so that SGD with lr g takes the step MEKF would with a constant P = P0 of gain g;
        for Adam, in parameter units (Adam's steps are scale-free).
    betas, eps : Adam's moment decays and its denominator floor.
    adapt : int or "all"
    reset : {"trial", "keep"}
    diverge_ratio : float
        The divergence guard: the moving averages (factor 0.95) of the squared error,
        whitened by R, of the adapted network and of the offline one on the same pairs
        are kept; when the adapted one's exceeds `diverge_ratio` times the offline one's
        (and 1), the adaptation has diverged and restarts from the offline network
        (counted in ``n_resets``). A step that makes its own pair's error more than 4
        times worse is refused (counted in ``n_rejected``): a learning rate too large
        cannot blow the network up.
    """

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {
        "reset": ("trial", "keep"),
        "optimizer": ("sgd", "adam"),
    }
    _positive = ("_step",)  # fitted step sizes a model file must hold as made (> 0, finite)

    def __init__(
        self,
        feature_map: MLPFeatureMap,
        optimizer: Literal["sgd", "adam"] = "sgd",
        *,
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        adapt: int | str = 2,
        reset: Literal["trial", "keep"] = "trial",
        diverge_ratio: float = 10.0,
        name: str | None = None,
    ) -> None:
        super().__init__(feature_map, adapt=adapt, reset=reset)
        self.diverge_ratio = check_range(
            "diverge_ratio", diverge_ratio, 1.0, np.inf, high_open=True
        )
        check_choice("optimizer", optimizer, self._choices["optimizer"])
        self.optimizer = optimizer
        self.lr = check_range("lr", lr, 0.0, np.inf, low_open=True, high_open=True)
        if not isinstance(betas, tuple | list) or len(betas) != 2:
            raise ValueError(f"betas must be a pair (beta1, beta2), got {betas!r}")
        self.betas = (check_range("betas[0]", betas[0], 0.0, 1.0, high_open=True),
                      check_range("betas[1]", betas[1], 0.0, 1.0, high_open=True))  # fmt: skip
        self.eps = check_range("eps", eps, 0.0, np.inf, low_open=True, high_open=True)
        self.name = name or optimizer
        self.n_resets = 0
        self.n_rejected = 0

    def fit(self, train: Any) -> OnlineGradientPredictor:
        """R (and the whitening) from the training residuals."""
        S, _ = self._fit_windows(train)
        self._Rinv = np.linalg.inv(self._noise())
        self._step = self.lr * self._unit(S) if self.optimizer == "sgd" else self.lr
        self._ready = False
        return self

    def _new(self) -> None:
        self._net = self._network()  # the network and its Jacobian (no filtering)
        self.x = self._net.x0.copy()
        self._m = np.zeros_like(self.x)
        self._v = np.zeros_like(self.x)
        self._t = 0
        self._err = self._err0 = 1.0  # moving averages of the whitened squared errors

    def _learn(self, h: FloatArray, target: FloatArray) -> None:
        with np.errstate(over="ignore", invalid="ignore"):
            self._gradient_step(h, target)

    def _gradient_step(self, h: FloatArray, target: FloatArray) -> None:
        y, H = jacobian(self._net.consts, self.x, h)
        e = self._Rinv @ (target - y)
        u = float(e @ (target - y)) / e.size
        r0 = target - jacobian(self._net.consts, self._net.x0, h)[0]  # the offline network
        self._err = 0.95 * self._err + 0.05 * u
        self._err0 = 0.95 * self._err0 + 0.05 * float(r0 @ (self._Rinv @ r0)) / e.size
        if not np.isfinite(u) or self._err > self.diverge_ratio * max(self._err0, 1.0):
            # health check: far worse than not adapting at all: diverged
            self._new()
            self.n_resets += 1
            return
        grad = -H.T @ e  # of 1/2 e^T R^-1 e
        if self.optimizer == "sgd":
            step = self._step * grad
        else:
            b1, b2 = self.betas
            self._t += 1
            self._m = b1 * self._m + (1 - b1) * grad
            self._v = b2 * self._v + (1 - b2) * grad * grad
            mh = self._m / (1 - b1**self._t)
            vh = self._v / (1 - b2**self._t)
            step = self._step * mh / (np.sqrt(vh) + self.eps)
        new = self.x - step
        y_new = jacobian(self._net.consts, new, h)[0]
        r = target - y_new
        u_new = float(r @ (self._Rinv @ r)) / r.size
        # health check: a step that makes this very pair's error much worse (or not
        # finite) overshot; it is refused, and the parameters stay where they were
        if np.isfinite(u_new) and u_new <= max(4.0 * u, 1.0):
            self.x = new
        else:
            self.n_rejected += 1

    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        h, off = self._current()
        y = jacobian(self._net.consts, self.x, h)[0]
        return y + off, self._noise().copy()
