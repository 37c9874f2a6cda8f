"""Shared machinery of the RLS-PAA filters: state, MSEE bookkeeping, snapshots, I/O.

The two public filters (:class:`~nnrls.filters.RLSPAAFilter` for the paper's Kronecker
model and :class:`~nnrls.filters.LinearRLSPAAFilter` for any measurement matrix) differ
only in how a measurement model acts; everything else lives here and calls the pure
kernels of :mod:`nnrls.filters.rls_kernels`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .._validation import (
    FloatArray,
    as_covariance,
    as_finite_array,
    as_positive_definite,
    check_int,
    check_range,
)
from . import rls_kernels as rk
from ._rls_state import RLSPAAStateMixin

MseeMode = Literal["structured", "dense", "off"]
AntiWindup = Literal["regularized", "trace"]

_MSEE_MODES = ("structured", "dense", "off")
_ANTI_WINDUP = (None, "regularized", "trace")


@dataclass(frozen=True)
class RLSPAABatchResult:
    """Outputs of ``batch_filter``: one row per step, read-only arrays.

    Attributes
    ----------
    means : numpy.ndarray, shape (T, n_outputs)
        A-priori forecasts :math:`\\hat x(k+1|k)`, made before the update of step k.
    covariances : numpy.ndarray, shape (T, n_outputs, n_outputs)
        Their MSEE :math:`X_{xx}(k+1|k)` (the noise W alone when MSEE is off).
    innovations : numpy.ndarray, shape (T, n_outputs)
        A-priori errors ``z - mean``; NaN where the measurement was missing.
    log_likelihoods : numpy.ndarray, shape (T,)
        Gaussian log-likelihood of each innovation; NaN where missing.
    thetas : numpy.ndarray
        Posterior parameters after each step, ``(T,) + theta.shape``.
    Fs : numpy.ndarray or None
        Posterior gains ``(T,) + F.shape`` when ``store_F=True``.
    """

    means: FloatArray
    covariances: FloatArray
    innovations: FloatArray
    log_likelihoods: FloatArray
    thetas: FloatArray
    Fs: FloatArray | None = None


def _freeze(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


class RLSPAABase(RLSPAAStateMixin, ABC):
    """Common state and bookkeeping of the RLS-PAA filters (not used directly)."""

    n_outputs: int
    n_params: int

    def __init__(
        self,
        *,
        n_params: int,
        n_outputs: int,
        gain_dim: int,
        theta_shape: tuple[int, ...],
        theta: Any,
        lam1: float,
        lam2: float,
        F0: Any,
        var_w: Any,
        window: int,
        msee: MseeMode,
        drift: bool,
        anti_windup: AntiWindup | None,
        max_trace: float | None,
        X_theta0: Any,
    ) -> None:
        self.n_params = n_params
        self.n_outputs = n_outputs
        self._theta_shape = theta_shape
        self._gain_dim = gain_dim
        self.lam1 = check_range("lam1", lam1, 0.0, 1.0, low_open=True)
        self.lam2 = check_range("lam2", lam2, 0.0, 2.0)
        if msee not in _MSEE_MODES:
            raise ValueError(f"msee must be one of {_MSEE_MODES}, got {msee!r}")
        if anti_windup not in _ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {_ANTI_WINDUP}, got {anti_windup!r}")
        self.msee: MseeMode = msee
        self.drift = bool(drift)
        self.anti_windup: AntiWindup | None = anti_windup
        self.window = check_int("window", window)
        self.F0 = as_positive_definite("F0", F0, gain_dim)
        self._F0_inv = np.linalg.inv(self.F0)
        self.max_trace = (
            float(np.trace(self.F0))
            if max_trace is None
            else check_range("max_trace", max_trace, 0.0, np.inf, low_open=True, high_open=True)
        )
        self._W = as_covariance("var_w", var_w, n_outputs)
        self._theta = (
            np.zeros(theta_shape)
            if theta is None
            else as_finite_array("theta", theta, theta_shape)
        )
        self._F: FloatArray = self.F0.copy()
        self._E: FloatArray = np.zeros(n_params)
        self._changes: FloatArray = np.zeros((self.window, n_params))
        self.z: FloatArray | None = None
        self.y: FloatArray | None = None
        self.S: FloatArray | None = None
        self._log_likelihood: float | None = None
        self._n_changes = 0
        self._change_pos = 0
        self.k = 0
        # Covariance representation: "factored" (P = W (x) N, Kronecker model only),
        # "central" (P = X - E E^T, dense), "literal" (X itself), or "off".
        self._cov_kind: str
        self._N: FloatArray | None = None
        self._C: FloatArray | None = None
        self._W_factor: FloatArray | None = None
        if msee == "off":
            self._cov_kind = "off"
        elif msee == "dense":
            self._cov_kind = "literal"
            self._C = self._initial_cov(X_theta0)
        elif X_theta0 is None and self._supports_factored():
            self._cov_kind = "factored"
            self._N = np.zeros((gain_dim, gain_dim))
            self._W_factor = self._W.copy()
        else:
            self._cov_kind = "central"
            self._C = self._initial_cov(X_theta0)
        self._reset_outputs()
        self.theta_prior = self._theta.copy()
        self.F_prior = self._F.copy()
        self.theta_post = self._theta.copy()
        self.F_post = self._F.copy()

    # ------------------------------------------------------------------ model hooks
    @abstractmethod
    def _check_model(self, model: Any) -> FloatArray: ...

    @abstractmethod
    def _mean(self, theta: FloatArray, model: FloatArray) -> FloatArray: ...

    @abstractmethod
    def _adapt(
        self, model: FloatArray, z: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]: ...

    @abstractmethod
    def _dense_H(self, model: FloatArray) -> FloatArray: ...

    @abstractmethod
    def _dense_G(self, gain: FloatArray) -> FloatArray: ...

    @abstractmethod
    def _central_update(
        self, P: FloatArray, model: FloatArray, gain: FloatArray, W: FloatArray
    ) -> FloatArray: ...

    @abstractmethod
    def _expected_error(
        self, model: FloatArray, gain: FloatArray, dtheta: FloatArray
    ) -> FloatArray: ...

    @abstractmethod
    def _forecast_cov_central(self, model: FloatArray, W: FloatArray) -> FloatArray: ...

    def _supports_factored(self) -> bool:
        return False

    def _factored_update(self, model: FloatArray, gain: FloatArray) -> FloatArray:
        raise NotImplementedError

    # ------------------------------------------------------------------ properties
    @property
    def theta(self) -> FloatArray:
        """Parameter estimate (a copy is taken on assignment, which is validated)."""
        return self._theta

    @theta.setter
    def theta(self, value: Any) -> None:
        self._theta = as_finite_array("theta", value, self._theta_shape)

    @property
    def F(self) -> FloatArray:
        """The adaptation gain of the paper (the KF covariance, up to scale)."""
        return self._F

    @F.setter
    def F(self, value: Any) -> None:
        self._F = as_covariance("F", value, self._gain_dim)

    @property
    def W(self) -> FloatArray:
        """Measurement noise covariance Var(w), (n_outputs, n_outputs)."""
        return self._W

    @W.setter
    def W(self, value: Any) -> None:
        self._W = as_covariance("var_w", value, self.n_outputs)

    @property
    def x(self) -> FloatArray:
        """filterpy's name for the state: the parameters flattened output-major."""
        return self._theta.reshape(-1)

    @property
    def E(self) -> FloatArray:
        """Expected parameter error E[theta_tilde], (n_params,)."""
        return self._E

    @property
    def X_theta(self) -> FloatArray | None:
        """MSEE of the parameters, E[theta_tilde theta_tilde^T]; None with MSEE off."""
        if self._cov_kind == "off":
            return None
        if self._cov_kind == "literal":
            return None if self._C is None else self._C.copy()
        return self._central_cov() + np.outer(self._E, self._E)

    @property
    def P(self) -> FloatArray | None:
        """filterpy's name for the state covariance: :attr:`X_theta`."""
        return self.X_theta

    @property
    def dtheta(self) -> FloatArray:
        """Drift estimate: mean of the last ``window`` parameter changes (0 before any)."""
        if self._n_changes == 0:
            return np.zeros(self.n_params)
        mean: FloatArray = self._changes[: self._n_changes].mean(axis=0)
        return mean

    @property
    def log_likelihood(self) -> float:
        """Log-likelihood of the last innovation under N(0, S), computed lazily."""
        if self._log_likelihood is None:
            if self.y is None or self.S is None:
                self._log_likelihood = float("nan")
            else:
                self._log_likelihood = rk.gaussian_logpdf(self.y, self.S)
        return self._log_likelihood

    @property
    def likelihood(self) -> float:
        """exp(log_likelihood), floored at the smallest positive float like filterpy."""
        ll = self.log_likelihood
        return float(max(np.exp(ll), np.finfo(float).tiny)) if np.isfinite(ll) else ll

    @property
    def mahalanobis(self) -> float:
        """Mahalanobis distance of the last innovation, sqrt(y^T S^-1 y)."""
        if self.y is None or self.S is None:
            return float("nan")
        return float(np.sqrt(self.y @ np.linalg.lstsq(self.S, self.y, rcond=None)[0]))

    # ------------------------------------------------------------------ internals
    def _initial_cov(self, X_theta0: Any) -> FloatArray:
        if X_theta0 is None:
            return np.zeros((self.n_params, self.n_params))
        return as_covariance("X_theta0", X_theta0, self.n_params)

    def _central_cov(self) -> FloatArray:
        if self._cov_kind == "factored":
            if self._N is None or self._W_factor is None:  # pragma: no cover - invariant
                raise RuntimeError("factored covariance without factor")
            return np.kron(self._W_factor, self._N)
        if self._C is None:  # pragma: no cover - invariant
            raise RuntimeError("no covariance is tracked")
        return self._C

    def _reset_outputs(self) -> None:
        self.z = None
        self.y = None
        self.S = None
        self._log_likelihood = None

    def _check_W(self, var_w: Any) -> FloatArray:
        return self._W if var_w is None else as_covariance("var_w", var_w, self.n_outputs)

    def _forecast_cov(self, model: FloatArray, W: FloatArray) -> FloatArray:
        kind = self._cov_kind
        if kind == "off":
            return W.copy()
        if kind == "factored":
            return self._forecast_cov_factored(model, W)
        if kind == "literal":
            H = self._dense_H(model)
            if self._C is None:  # pragma: no cover - invariant
                raise RuntimeError("no covariance is tracked")
            out: FloatArray = H @ self._C @ H.T + W
            return 0.5 * (out + out.T)
        return self._forecast_cov_central(model, W)

    def _forecast_cov_factored(self, model: FloatArray, W: FloatArray) -> FloatArray:
        raise NotImplementedError

    # ------------------------------------------------------------------ filter API
    def predict_measurement(self, model: Any, var_w: Any = None) -> tuple[FloatArray, FloatArray]:
        """Forecast and its MSEE for a measurement model, without changing the state.

        Returns ``(mean, X_xx)`` with ``X_xx = H X_theta H^T + W``.
        """
        m = self._check_model(model)
        W = self._check_W(var_w)
        return self._mean(self._theta, m), self._forecast_cov(m, W)

    def predict(self) -> None:
        r"""Time update: :math:`F \leftarrow F/\lambda_1` (or its anti-windup variant)."""
        if self.anti_windup == "regularized":
            F = rk.regularized_forget(self._F, self.lam1, self._F0_inv)
        else:
            F = rk.forget(self._F, self.lam1)
            if self.anti_windup == "trace":
                F = rk.bound_trace(F, self.max_trace)
        self._F = F
        self.theta_prior = self._theta.copy()
        self.F_prior = F.copy()

    def update(self, z: Any, model: Any = None, var_w: Any = None) -> None:
        """Measurement update with target z; ``z=None`` is a missing measurement.

        A missing measurement adapts nothing: theta, F and the MSEE stay as they are.
        `var_w`, if given, replaces W for this step only (like filterpy's ``R``). Any
        invalid argument raises before the state changes.
        """
        if z is None:
            self._reset_outputs()
            self.theta_post = self._theta.copy()
            self.F_post = self._F.copy()
            return
        zz = as_finite_array("z", z, (self.n_outputs,))
        self._update_checked(zz, self._check_model(model), self._check_W(var_w))

    def _update_checked(self, zz: FloatArray, mdl: FloatArray, W: FloatArray) -> None:
        S = self._forecast_cov(mdl, W)
        theta_new, F_new, gain, innovation = self._adapt(mdl, zz)
        kind = self._cov_kind
        if kind != "off" and self.drift:
            self._changes[self._change_pos] = (theta_new - self._theta).reshape(-1)
            self._change_pos = (self._change_pos + 1) % self.window
            self._n_changes = min(self._n_changes + 1, self.window)
        dtheta = self.dtheta
        if kind == "factored" and (
            self._W_factor is None or not np.array_equal(W, self._W_factor)
        ):
            self._C = self._central_cov()
            self._N = None
            self._cov_kind = kind = "central"
        if kind == "literal":
            if self._C is None:  # pragma: no cover - invariant
                raise RuntimeError("no covariance is tracked")
            self._C, self._E = rk.msee_literal(
                self._C, self._E, self._dense_H(mdl), self._dense_G(gain), W, dtheta
            )
        elif kind != "off":
            if kind == "factored":
                self._N = self._factored_update(mdl, gain)
            else:
                self._C = self._central_update(self._central_cov(), mdl, gain, W)
            self._E = self._expected_error(mdl, gain, dtheta)
        self._theta = theta_new
        self._F = F_new
        self.k += 1
        self.z = zz
        self.y = innovation
        self.S = S
        self.K = gain
        self._log_likelihood = None
        self.theta_post = theta_new.copy()
        self.F_post = F_new.copy()

    def step(self, z: Any, model: Any = None, var_w: Any = None) -> None:
        """One RLS-PAA step: :meth:`predict` then :meth:`update`."""
        if z is None:
            self.predict()
            self.update(None)
            return
        # validate first, so that a bad call changes nothing at all
        zz = as_finite_array("z", z, (self.n_outputs,))
        mdl = self._check_model(model)
        W = self._check_W(var_w)
        self.predict()
        self._update_checked(zz, mdl, W)

    def batch_filter(
        self,
        zs: Sequence[Any] | FloatArray,
        models: Sequence[Any] | FloatArray,
        *,
        store_F: bool = False,
    ) -> RLSPAABatchResult:
        """Run :meth:`step` over sequences, recording forecasts before each update.

        For each step: ``predict()``, ``predict_measurement(model)``, ``update(z, model)``.
        Entries of `zs` may be None (missing measurements). Equal to the explicit loop.
        """
        if len(zs) != len(models):
            raise ValueError(
                f"zs and the models must have the same length, got {len(zs)} and {len(models)}"
            )
        T = len(zs)
        means = np.empty((T, self.n_outputs))
        covs = np.empty((T, self.n_outputs, self.n_outputs))
        innov = np.full((T, self.n_outputs), np.nan)
        lls = np.full(T, np.nan)
        thetas = np.empty((T, *self._theta_shape))
        Fs = np.empty((T, self._gain_dim, self._gain_dim)) if store_F else None
        for i in range(T):
            model = models[i]
            self.predict()
            means[i], covs[i] = self.predict_measurement(model)
            self.update(zs[i], model)
            if zs[i] is not None:
                innov[i] = self.y
                lls[i] = self.log_likelihood
            thetas[i] = self._theta
            if Fs is not None:
                Fs[i] = self._F
        return RLSPAABatchResult(
            _freeze(means),
            _freeze(covs),
            _freeze(innov),
            _freeze(lls),
            _freeze(thetas),
            None if Fs is None else _freeze(Fs),
        )
