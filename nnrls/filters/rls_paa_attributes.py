r"""The attributes of :class:`~nnrls.filters.RLSPAAFilter`: filterpy's names, filterpy's meanings.

Every attribute is a view of the filter's state (read-only arrays; assigning a whole new
value is validated). With J filters each has a leading filter axis.

=================  ==========================================================
filterpy           here
=================  ==========================================================
``x``              the state: theta flattened output-major, (p,) with p = m n
``P``              its covariance, :math:`W \otimes N` (computed; read-only)
``R``              the measurement noise, the paper's :math:`W = Var(w_k)` (also ``W``)
``H``              none: :math:`\Phi = I_m \otimes \phi^T`, given by phi at each update
``F``              none (the parameters have no state transition); the paper's
                   adaptation gain F (eq. update_F) is ``gain``; reading ``f.F`` says so
``Q``              none: forgetting (``lam1``) plays its part
``alpha``          none: ``lam1`` is its counterpart (:math:`\alpha^2 = 1/\lambda_1`)
``K``              the gain matrix :math:`I_m \otimes K`, (p, m): x_post = x_prior + K y;
                   the RLS gain vector :math:`K = F_{k+1}\phi` is ``gain_vector``
``y``, ``S``       the innovation and its covariance, the a-priori forecast MSEE
                   :math:`X_{\tilde x\tilde x}(k+1|k)` (NaN before a measurement)
``z``              the last measurement (NaN after ``update(None)``)
``x_prior``, ...   ``x_prior``, ``P_prior`` after :meth:`predict`, ``x_post``,
                   ``P_post`` after :meth:`update` (and ``theta_``/``gain_`` ones)
``B``, ``u``       none (no control input)
likelihoods        ``log_likelihood``, ``likelihood``, ``mahalanobis`` of ``y``
=================  ==========================================================

Beyond filterpy: ``theta`` (m, n), the paper's MSEE
:math:`X_{\tilde\theta\tilde\theta} = P + E E^T` as ``X_theta``, the expected error
``E`` (m, n), the factor ``N`` (n, n), the initial gain ``F0``. Setting an attribute the
filter does not have raises an AttributeError naming those that can be set.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray, as_covariance, as_finite_array
from . import rls_paa_kernel as kernel
from . import rls_paa_step as step
from ._filterpy import Likelihoods, Track, guarded_setattr, read_only
from .config import RLSPAAConfig
from .rls_paa_step import GAIN_LIMIT

__all__ = ["KronAttributes"]

#: what filterpy users look for, and where it is here
_ELSEWHERE = {
    "F": "filterpy's F is the state transition, which RLS-PAA's parameters do not have "
    "(they are constant between updates); the paper's adaptation gain F is f.gain",
    "Q": "RLS-PAA has no process noise Q: forgetting (lam1) plays its part",
    "H": "the measurement matrix is I_m kron phi^T, given by phi at each update",
    "alpha": "filterpy's fading memory alpha is lam1 here (alpha**2 = 1 / lam1)",
    "B": "RLS-PAA has no control input",
    "u": "RLS-PAA has no control input",
}


def _option(name: str, doc: str, settable: bool = False) -> Any:
    def fget(self: Any) -> Any:
        return getattr(self._config, name)

    def fset(self: Any, value: Any) -> None:
        self.config = self._config.replace(**{name: value})

    return property(fget, fset if settable else None, doc=doc)


class KronAttributes(Likelihoods):
    """The attributes of the Kronecker RLS-PAA filter (see the module's table)."""

    __slots__ = ()
    _J: int
    _m: int
    _n: int
    _axis: bool
    _c: step.KronConstants
    _config: RLSPAAConfig
    _F0: FloatArray
    _W: FloatArray
    _t: Track

    @staticmethod
    def _constants(cfg: RLSPAAConfig, R0: FloatArray) -> step.KronConstants:
        information = cfg.anti_windup == "regularized"
        mu = (1.0 - cfg.lam1) * R0
        return step.KronConstants(cfg.lam1, cfg.lam2, information, cfg.drift, R0, mu)

    def _check_W(self, name: str, value: Any) -> FloatArray:
        J, m = self._J, self._m
        if self._axis and np.shape(value) == (J, m, m):
            arr = as_finite_array(name, value, (J, m, m))
            return np.stack([as_covariance(f"{name}[{j}]", arr[j], m) for j in range(J)])
        return np.broadcast_to(as_covariance(name, value, m), (J, m, m)).copy()

    def __setattr__(self, name: str, value: Any) -> None:
        guarded_setattr(self, name, value)

    def __getattr__(self, name: str) -> Any:
        if name in _ELSEWHERE:
            raise AttributeError(f"{type(self).__name__} has no {name}: {_ELSEWHERE[name]}")
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    # ------------------------------------------------------------------ views
    def _view(self, arr: Any, name: str) -> Any:
        if arr is None:
            return None
        return read_only(arr if self._axis else arr[0], name)

    @property
    def config(self) -> RLSPAAConfig:
        """The options (replace them with ``f.config = f.config.replace(...)``)."""
        return self._config

    @config.setter
    def config(self, value: RLSPAAConfig) -> None:
        if not isinstance(value, RLSPAAConfig):
            raise TypeError(f"config must be an RLSPAAConfig, got {type(value).__name__}")
        old = self._config
        for name in ("window", "msee", "anti_windup", "F0", "var_w"):
            if not np.array_equal(getattr(value, name), getattr(old, name)):
                raise ValueError(f"config.{name} cannot change after construction")
        if value.backend == "compiled":
            kernel.require()
        self._prior_state()  # the last step's prior, made with the settings it ran with
        self._config, self._c = value, self._constants(value, self._c.R0)

    lam1 = _option("lam1", r"Forgetting factor :math:`\lambda_1` (assignment is validated).", True)
    lam2 = _option("lam2", r"Gain weight :math:`\lambda_2` (assignment is validated).", True)
    window = _option("window", r":math:`n_w`, the changes averaged into :math:`\delta\theta`.")
    msee = _option("msee", 'The MSEE mode, "structured" or "off".')
    drift = _option("drift", "Whether the drift estimate enters E.")
    anti_windup = _option("anti_windup", '"regularized" (the default) or None (the paper).')

    F0 = property(lambda self: read_only(self._F0, "F0"), doc="The paper's initial gain F0.")
    n_features = property(lambda self: self._n, doc="n, the length of phi.")
    n_outputs = property(lambda self: self._m, doc="m, the number of outputs.")
    n_filters = property(lambda self: self._J, doc="J, the number of filters (1: one filter).")
    shape = property(lambda self: (self._J, self._m, self._n), doc="(J, m, n).")
    dim_x = property(lambda self: self._m * self._n, doc="filterpy's state dimension p = m n.")
    dim_z = property(lambda self: self._m, doc="filterpy's measurement dimension m.")

    @property
    def k(self) -> Any:
        """Number of updates made with a measurement (per filter with J filters)."""
        k = self._t.state.k
        return k.copy() if self._axis else int(k[0])

    @property
    def theta(self) -> Any:
        """Parameter estimate, (m, n) (read-only view; assigning a new one is validated)."""
        return self._view(self._t.state.theta, "theta")

    @theta.setter
    def theta(self, value: Any) -> None:
        th = as_finite_array("theta", value, self.theta.shape).reshape(self._J, self._m, self._n)
        self._commit(self._t.state._replace(theta=th))

    @property
    def x(self) -> Any:
        """filterpy's state: theta flattened output-major, (p,)."""
        return self._view(self._t.state.theta.reshape(self._J, -1), "x")

    @x.setter
    def x(self, value: Any) -> None:
        xx = as_finite_array("x", value, self.x.shape).reshape(self._J, self._m, self._n)
        self._commit(self._t.state._replace(theta=xx))

    def _F(self, state: step.KronState) -> FloatArray:
        if not self._c.information:
            return state.gain
        F: FloatArray = np.linalg.inv(state.gain)
        return 0.5 * (F + F.transpose(0, 2, 1))

    @property
    def gain(self) -> Any:
        """The paper's adaptation gain F, (n, n) (the KF covariance up to scale).

        With stabilised forgetting the filter carries :math:`R = F^{-1}` and F is
        computed on access. Assignment is validated (symmetric positive definite).
        """
        return self._view(self._F(self._t.state), "gain")

    @gain.setter
    def gain(self, value: Any) -> None:
        J, n = self._J, self._n  # F may wind up (plain forgetting) to GAIN_LIMIT
        F = as_finite_array("gain", value, self.gain.shape, limit=GAIN_LIMIT).reshape(J, n, n)
        G = np.stack([as_covariance("gain", F[j], n, definite=True, limit=GAIN_LIMIT)
                      for j in range(J)])  # fmt: skip
        self._commit(self._t.state._replace(gain=np.linalg.inv(G) if self._c.information else G))

    @property
    def W(self) -> Any:
        """Measurement noise covariance Var(w), (m, m); filterpy's R.

        The parameter covariance is :math:`P = W \\otimes N` with the current W: a new W
        rescales it (exact while W stays the same; a W that changes shape from step to
        step is :class:`~nnrls.filters.LinearRLSPAAFilter`'s central MSEE).
        """
        return self._view(self._W, "W")

    @W.setter
    def W(self, value: Any) -> None:
        self._W = self._check_W("W", value)

    @property
    def R(self) -> Any:
        """filterpy's name for the measurement noise: :attr:`W` (assignment sets W)."""
        return self._view(self._W, "R")

    @R.setter
    def R(self, value: Any) -> None:
        self._W = self._check_W("R", value)

    @property
    def E(self) -> Any:
        """Expected parameter error :math:`E[\\tilde\\theta]`, (m, n); None, MSEE off."""
        return self._view(self._t.state.E, "E")

    @property
    def N(self) -> Any:
        """The MSEE factor N of :math:`P = W \\otimes N`, (n, n); None with the MSEE off."""
        return self._view(self._t.state.N, "N")

    def _cov_parts(self, state: step.KronState | None = None) -> Any:
        s = self._t.state if state is None else state
        return None if s.N is None else (self._W, s.N, s.E)

    def _cov_from(self, parts: Any, second_moment: bool = False) -> Any:
        if parts is None:
            return None
        W, N, E = parts
        P = np.einsum("jab,jcd->jacbd", W, N).reshape(self._J, self.dim_x, self.dim_x)
        if second_moment:
            e = E.reshape(self._J, -1)
            P = P + e[:, :, None] * e[:, None, :]
        return P if self._axis else P[0]

    def _moment(self, state: step.KronState, name: str, second: bool = False) -> Any:
        out = self._cov_from(self._cov_parts(state), second)
        return None if out is None else read_only(out, name)

    @property
    def P(self) -> Any:
        """Covariance of the parameter estimate, :math:`W \\otimes N`, (p, p) (computed)."""
        return self._moment(self._t.state, "P")

    @property
    def X_theta(self) -> Any:
        """The paper's MSEE :math:`X_{\\tilde\\theta\\tilde\\theta} = P + E E^T`, (p, p)."""
        return self._moment(self._t.state, "X_theta", True)

    def _prior_state(self) -> Any:
        if self._t.prior is None:  # after a fused step: the time update of the old state
            self._t.prior = step.predict(self._t.prior_of, self._c)
        return self._t.prior

    x_prior = property(lambda self: self._view(self._prior_state().theta.reshape(self._J, -1),
                       "x_prior"), doc="x after the last predict.")  # fmt: skip
    x_post = property(lambda self: self._view(self._t.post.theta.reshape(self._J, -1),
                      "x_post"), doc="x after the last update.")  # fmt: skip
    theta_prior = property(lambda self: self._view(self._prior_state().theta, "theta_prior"),
                           doc="theta after the last predict.")  # fmt: skip
    theta_post = property(lambda self: self._view(self._t.post.theta, "theta_post"),
                          doc="theta after the last update.")  # fmt: skip
    P_prior = property(lambda self: self._moment(self._prior_state(), "P_prior"),
                       doc="P after the last predict.")  # fmt: skip
    P_post = property(lambda self: self._moment(self._t.post, "P_post"),
                      doc="P after the last update.")  # fmt: skip
    gain_prior = property(lambda self: self._view(self._F(self._prior_state()), "gain_prior"),
                          doc="The adaptation gain F after the last predict.")  # fmt: skip
    gain_post = property(lambda self: self._view(self._F(self._t.post), "gain_post"),
                         doc="The adaptation gain F after the last update.")  # fmt: skip

    def _output(self, i: int, name: str) -> Any:
        if self._t.out is None:
            shape = [(self._m,), (self._m, self._m), (self._n,)][i]
            return self._view(np.full((self._J, *shape), np.nan), name)
        return self._view(self._t.out[i], name)

    z = property(lambda self: self._view(self._t.z, "z"), doc="The last measurement, (m,).")
    y = property(lambda self: self._output(0, "y"), doc="The last innovation z - H x, (m,).")
    S = property(lambda self: self._output(1, "S"), doc="Its covariance, X_xx(k+1|k), (m, m).")
    gain_vector = property(lambda self: self._output(2, "gain_vector"),
                           doc="The RLS gain K = F phi of the last update, (n,).")  # fmt: skip

    @property
    def K(self) -> Any:
        """filterpy's gain matrix :math:`I_m \\otimes K`, (p, m): x_post = x_prior + K y."""
        k = np.asarray(self._output(2, "K")).reshape(self._J, self._n)
        G = np.einsum("ab,jn->janb", np.eye(self._m), k).reshape(self._J, self.dim_x, self._m)
        return self._view(G, "K")

    def _commit(self, state: step.KronState) -> None:
        t = self._t
        t.state = t.prior = t.prior_of = t.post = state
        t.buf = t.prev = None  # `state` shares arrays with the buffers: never reuse them
