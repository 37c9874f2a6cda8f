r"""RLS-PAA: recursive least squares parameter adaptation with MSEE propagation.

The filter of Cheng, Zhao, Liu and Tomizuka, "Human Motion Prediction using
Semi-adaptable Neural Networks", in filterpy's predict/update vocabulary. The state is
the last layer's parameters :math:`\theta`; the frozen network's features
:math:`\phi(s_k)` give the measurement matrix :math:`\Phi_k = I_m \otimes \phi^T`.

.. math::

    \text{predict:}\quad & F \leftarrow F / \lambda_1 \\
    \text{update:}\quad & K = \frac{F\phi}{1 + \lambda_2 \phi^T F \phi}, \quad
        \theta_j \leftarrow \theta_j + K (z_j - \phi^T\theta_j), \quad
        F \leftarrow F - \lambda_2 K \phi^T F

and the MSEE of the forecast, :math:`X_{xx}(k+1|k) = \Phi_k X_{\tilde\theta\tilde\theta}(k)
\Phi_k^T + W`, is propagated as described in :mod:`nnrls.filters.rls_kernels`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray, as_finite_array, check_int
from . import rls_kernels as rk
from ._rls_base import AntiWindup, MseeMode, RLSPAABase, RLSPAABatchResult

__all__ = ["LinearRLSPAAFilter", "RLSPAABatchResult", "RLSPAAFilter"]


class RLSPAAFilter(RLSPAABase):
    r"""RLS-PAA on the last layer of a network: the paper's filter.

    Parameters
    ----------
    n_features : int
        Length :math:`n_h` of the feature vector :math:`\phi` (trailing 1 included).
    n_outputs : int
        Number of outputs :math:`3M`.
    theta : array_like, shape (n_outputs, n_features), optional
        Initial parameters, one row per output (default zeros).
    lam1 : float, default 0.998
        Forgetting factor :math:`\lambda_1 \in (0, 1]`.
    lam2 : float, default 1.0
        Gain weight :math:`\lambda_2 \in [0, 2]`.
    F0 : float, array_like (n_features,) or (n_features, n_features), default 1000
        Initial gain; a scalar means ``F0 * I``.
    var_w : float, array_like (n_outputs,) or (n_outputs, n_outputs), default 1e-4
        Measurement noise :math:`W = \mathrm{Var}(w_k)`.
    window : int, default 10
        :math:`n_w`, the number of recent parameter changes averaged into
        :math:`d\theta_k`.
    msee : {"structured", "dense", "off"}, default "structured"
        How the MSEE is propagated: the fast structured update, the dense literal formula
        of the paper (a test oracle, O(p^3) per step), or not at all (theta and F only).
    drift : bool, default True
        Include the drift terms :math:`d\theta_k`; False propagates the MSEE of a
        time-invariant parameter.
    anti_windup : {None, "regularized", "trace"}, default None
        Keep F bounded when some features are never excited. ``"regularized"``:
        :math:`F^{-1} \leftarrow \lambda_1 F^{-1} + (1-\lambda_1) F_0^{-1}` in
        :meth:`predict` (Kulhavý and Zarrop's stabilised forgetting, which bounds F by
        F0 in unexcited directions); ``"trace"``: scale F down to ``tr F <= max_trace``
        (Landau's bounded-trace gain). None, as in the paper.
    max_trace : float, optional
        Bound of the trace for ``anti_windup="trace"`` (default ``tr F0``).
    X_theta0 : array_like (p, p), optional
        Initial MSEE of the parameters (default 0).

    Attributes
    ----------
    theta, F, W, E, X_theta
        The state; ``x`` and ``P`` are filterpy's names for ``theta.ravel()`` and
        ``X_theta``.
    theta_prior, F_prior, theta_post, F_post
        Copies taken at the end of :meth:`predict` and :meth:`update`.
    y, S, K, z
        Last innovation, its covariance (the a-priori :math:`X_{xx}`), gain and target.
    log_likelihood, likelihood, mahalanobis
        Of the last innovation, computed on first access.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> true = np.array([[1.0, -2.0, 0.5]])
    >>> f = RLSPAAFilter(n_features=3, n_outputs=1, lam1=1.0, var_w=0.01)
    >>> for _ in range(200):
    ...     phi = np.append(rng.normal(size=2), 1.0)
    ...     f.step(true @ phi + 0.1 * rng.normal(size=1), phi)
    >>> np.round(f.theta, 1)
    array([[ 1. , -2. ,  0.5]])
    >>> mean, cov = f.predict_measurement(np.array([0.0, 0.0, 1.0]))
    >>> cov.shape
    (1, 1)
    """

    def __init__(
        self,
        n_features: int,
        n_outputs: int,
        theta: Any = None,
        *,
        lam1: float = 0.998,
        lam2: float = 1.0,
        F0: Any = 1000.0,
        var_w: Any = 1e-4,
        window: int = 10,
        msee: MseeMode = "structured",
        drift: bool = True,
        anti_windup: AntiWindup | None = None,
        max_trace: float | None = None,
        X_theta0: Any = None,
    ) -> None:
        self.n_features = check_int("n_features", n_features)
        n_out = check_int("n_outputs", n_outputs)
        super().__init__(
            n_params=self.n_features * n_out,
            n_outputs=n_out,
            gain_dim=self.n_features,
            theta_shape=(n_out, self.n_features),
            theta=theta,
            lam1=lam1,
            lam2=lam2,
            F0=F0,
            var_w=var_w,
            window=window,
            msee=msee,
            drift=drift,
            anti_windup=anti_windup,
            max_trace=max_trace,
            X_theta0=X_theta0,
        )
        self.K: FloatArray = np.zeros(self.n_features)

    def _check_model(self, model: Any) -> FloatArray:
        return as_finite_array("phi", model, (self.n_features,))

    def _mean(self, theta: FloatArray, model: FloatArray) -> FloatArray:
        out: FloatArray = theta @ model
        return out

    def _adapt(
        self, model: FloatArray, z: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        a = rk.adapt_kron(self._theta, self._F, model, z, self.lam2)
        return a.theta, a.F, a.K, a.innovation

    def _dense_H(self, model: FloatArray) -> FloatArray:
        return rk.kron_measurement_matrix(model, self.n_outputs)

    def _dense_G(self, gain: FloatArray) -> FloatArray:
        return rk.kron_gain_matrix(gain, self.n_outputs)

    def _central_update(
        self, P: FloatArray, model: FloatArray, gain: FloatArray, W: FloatArray
    ) -> FloatArray:
        return rk.msee_central_kron(P, model, gain, W)

    def _expected_error(
        self, model: FloatArray, gain: FloatArray, dtheta: FloatArray
    ) -> FloatArray:
        return rk.expected_error_kron(self._E, model, gain, dtheta)

    def _forecast_cov_central(self, model: FloatArray, W: FloatArray) -> FloatArray:
        return rk.forecast_cov_kron(self._central_cov(), self._E, model, W)

    def _supports_factored(self) -> bool:
        return True

    def _factored_update(self, model: FloatArray, gain: FloatArray) -> FloatArray:
        if self._N is None:  # pragma: no cover - invariant
            raise RuntimeError("factored covariance without factor")
        return rk.msee_factored_kron(self._N, model, gain)

    def _forecast_cov_factored(self, model: FloatArray, W: FloatArray) -> FloatArray:
        if self._N is None or self._W_factor is None:  # pragma: no cover - invariant
            raise RuntimeError("factored covariance without factor")
        return rk.forecast_cov_factored(self._N, self._E, model, self._W_factor, W)

    # filterpy-style signatures with the paper's argument name
    def predict_measurement(self, phi: Any, var_w: Any = None) -> tuple[FloatArray, FloatArray]:
        """Forecast :math:`\\hat x(k+1|k) = \\Phi\\theta` and its MSEE, no state change.

        Parameters
        ----------
        phi : array_like, shape (n_features,)
            Features of the current input.
        var_w : optional
            Noise covariance for this forecast (default :attr:`W`).

        Returns
        -------
        mean : numpy.ndarray, shape (n_outputs,)
        cov : numpy.ndarray, shape (n_outputs, n_outputs)
            :math:`X_{xx}(k+1|k) = \\Phi X_{\\tilde\\theta\\tilde\\theta} \\Phi^T + W`.
        """
        return super().predict_measurement(phi, var_w)

    def update(self, z: Any, phi: Any = None, var_w: Any = None) -> None:
        """Adapt with target z (shape (n_outputs,)) for features phi; z=None skips."""
        super().update(z, phi, var_w)

    def step(self, z: Any, phi: Any = None, var_w: Any = None) -> None:
        """:meth:`predict` then :meth:`update`."""
        super().step(z, phi, var_w)

    def batch_filter(self, zs: Any, phis: Any, *, store_F: bool = False) -> RLSPAABatchResult:
        """Filter whole sequences; ``zs`` (T, n_outputs) or a list with None, ``phis`` (T, n).

        Examples
        --------
        >>> f = RLSPAAFilter(n_features=2, n_outputs=1, lam1=1.0)
        >>> res = f.batch_filter(np.ones((5, 1)), np.ones((5, 2)))
        >>> res.means.shape, res.covariances.shape
        ((5, 1), (5, 1, 1))
        """
        return super().batch_filter(zs, phis, store_F=store_F)


class LinearRLSPAAFilter(RLSPAABase):
    r"""RLS-PAA for any linear-in-parameters model :math:`z_k = H_k \theta + w_k`.

    The same update and MSEE code as :class:`RLSPAAFilter`, with a full measurement
    matrix ``H`` (n_outputs x n_params) passed to :meth:`update` instead of features, and
    a full gain F of size n_params x n_params. With :math:`H = I_m \otimes \phi^T` it
    reproduces :class:`RLSPAAFilter`.

    Parameters are those of :class:`RLSPAAFilter` with ``n_params`` in place of
    ``n_features`` and ``theta`` a vector of length n_params.

    Examples
    --------
    >>> f = LinearRLSPAAFilter(n_params=2, n_outputs=1, lam1=1.0, F0=100.0)
    >>> for t in range(50):
    ...     H = np.array([[1.0, t / 10]])
    ...     f.step(H @ np.array([2.0, -1.0]), H)
    >>> np.round(f.theta, 3)
    array([ 2., -1.])
    """

    def __init__(
        self,
        n_params: int,
        n_outputs: int,
        theta: Any = None,
        *,
        lam1: float = 0.998,
        lam2: float = 1.0,
        F0: Any = 1000.0,
        var_w: Any = 1e-4,
        window: int = 10,
        msee: MseeMode = "structured",
        drift: bool = True,
        anti_windup: AntiWindup | None = None,
        max_trace: float | None = None,
        X_theta0: Any = None,
    ) -> None:
        p = check_int("n_params", n_params)
        super().__init__(
            n_params=p,
            n_outputs=check_int("n_outputs", n_outputs),
            gain_dim=p,
            theta_shape=(p,),
            theta=theta,
            lam1=lam1,
            lam2=lam2,
            F0=F0,
            var_w=var_w,
            window=window,
            msee=msee,
            drift=drift,
            anti_windup=anti_windup,
            max_trace=max_trace,
            X_theta0=X_theta0,
        )
        self.K: FloatArray = np.zeros((p, self.n_outputs))

    def _check_model(self, model: Any) -> FloatArray:
        return as_finite_array("H", model, (self.n_outputs, self.n_params))

    def _mean(self, theta: FloatArray, model: FloatArray) -> FloatArray:
        out: FloatArray = model @ theta
        return out

    def _adapt(
        self, model: FloatArray, z: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        a = rk.adapt_linear(self._theta, self._F, model, z, self.lam2)
        return a.theta, a.F, a.G, a.innovation

    def _dense_H(self, model: FloatArray) -> FloatArray:
        return model

    def _dense_G(self, gain: FloatArray) -> FloatArray:
        return gain

    def _central_update(
        self, P: FloatArray, model: FloatArray, gain: FloatArray, W: FloatArray
    ) -> FloatArray:
        return rk.msee_central_linear(P, model, gain, W)

    def _expected_error(
        self, model: FloatArray, gain: FloatArray, dtheta: FloatArray
    ) -> FloatArray:
        return rk.expected_error_linear(self._E, model, gain, dtheta)

    def _forecast_cov_central(self, model: FloatArray, W: FloatArray) -> FloatArray:
        return rk.forecast_cov_linear(self._central_cov(), self._E, model, W)
