r"""RLS-PAA for any linear-in-parameters model :math:`z_k = H_k\theta + w_k`: the reference.

:class:`LinearRLSPAAFilter` takes a full measurement matrix H (m x p) at each update,
a full gain F (p x p), any noise R at each step, a given initial MSEE, and the MSEE
either in central form (:math:`X = P + E E^T` with a dense P, the default) or by the
paper's literal formula (``msee="dense"``, :math:`O(p^3)` a step: the tests' oracle).
With :math:`H = I_m \otimes \phi^T` it is :class:`~nnrls.filters.RLSPAAFilter`, which
the tests check. With :math:`A = I - GH`,

.. math::

    G &= F H^T (I + \lambda_2 H F H^T)^{-1}, \quad \theta \leftarrow \theta + G\tilde x,
    \quad F \leftarrow F - \lambda_2 G H F \quad (R \leftarrow R + \lambda_2 H^T H,\
    G = R^{-1} H^T), \\
    E &\leftarrow A E + \delta\theta, \quad
    X \leftarrow A X A^T + G W G^T + E\,\delta\theta^T + \delta\theta E^T
        - \delta\theta\,\delta\theta^T \quad\text{(literal)}, \\
    P &\leftarrow A P A^T + G W G^T = P - (G V + V^T G^T), \
        V = HP - \tfrac12 (HPH^T + W) G^T \quad\text{(central, the drift terms cancel)}.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv

from .._validation import FloatArray, as_covariance, as_finite_array, check_int
from ._filterpy import (
    Likelihoods,
    RLSPAABatchResult,
    Track,
    filter_repr,
    guarded_setattr,
    read_only,
    run_batch,
)
from .config import RLSPAAConfig
from .errors import FilterDivergenceError, FilterResetWarning
from .persistence import LINEAR_FORMAT, check_int_entry, check_matrix, options_from_dict

__all__ = ["LinearRLSPAAFilter", "linear_update", "msee_literal"]


class LinearState(NamedTuple):
    """The state of a linear RLS-PAA filter (arrays never changed in place)."""

    theta: FloatArray  #: (p,)
    gain: FloatArray  #: (p, p) F, or R = F^-1 in information form
    E: FloatArray  #: (p,) expected parameter error
    M: FloatArray | None  #: (p, p) P (central) or X (dense); None with the MSEE off
    changes: FloatArray  #: (w, p) the last parameter changes
    n_changes: int
    pos: int
    k: int


def msee_literal(
    X: FloatArray, E: FloatArray, H: FloatArray, G: FloatArray, W: FloatArray, dtheta: FloatArray
) -> tuple[FloatArray, FloatArray]:
    r"""The paper's MSEE update, literally, with dense matrices (the test oracle).

    Eqs. (expectation of parameter estimation error) and
    (parameter-estimation-error-covariance) with the gain used, :math:`A = I - GH`:
    returns :math:`(X', E')`. Costs :math:`O(p^3)`.
    """
    A = np.eye(X.shape[0]) - G @ H
    E2 = A @ E + dtheta
    X2 = (
        A @ X @ A.T + G @ W @ G.T
        + np.outer(E2, dtheta) + np.outer(dtheta, E2) - np.outer(dtheta, dtheta)
    )  # fmt: skip
    return 0.5 * (X2 + X2.T), E2


def linear_update(
    s: LinearState,
    H: FloatArray,
    z: FloatArray,
    W: FloatArray,
    cfg: RLSPAAConfig,
) -> tuple[LinearState, FloatArray, FloatArray, FloatArray, float]:
    """The measurement update (gain already forgotten); returns the new state and the
    innovation, its covariance, the gain matrix G and the denominator. Pure."""
    m, p = H.shape
    lam2, dense = cfg.lam2, cfg.msee == "dense"
    E, M = s.E, s.M
    if M is None:
        S = W.copy()
    else:
        e = H @ E
        S = H @ M @ H.T + (0.0 if dense else np.outer(e, e)) + W
        S = 0.5 * (S + S.T)
    innov = z - H @ s.theta
    if cfg.anti_windup == "regularized":
        gain = s.gain + lam2 * (H.T @ H)
        gain = 0.5 * (gain + gain.T)
        _, G, info = dposv(gain, np.ascontiguousarray(H.T))
        if info != 0:
            G = np.full((p, m), np.nan)
        low = np.linalg.eigvalsh(np.eye(m) - lam2 * (H @ G)) if np.isfinite(G).all() else [np.nan]
        denom = 1.0 / float(low[-1]) if low[0] > 0 else float("nan")
    else:
        FHt = s.gain @ H.T
        D = np.eye(m) + lam2 * (H @ FHt)
        G = np.linalg.solve(D, FHt.T).T
        gain = s.gain - lam2 * (G @ FHt.T)
        gain = 0.5 * (gain + gain.T)
        denom = float(np.linalg.eigvalsh(0.5 * (D + D.T))[0]) if np.isfinite(D).all() else np.nan
    theta = s.theta + G @ innov
    changes, nc, pos = s.changes, s.n_changes, s.pos
    if M is not None:
        if cfg.drift:
            changes = changes.copy()
            changes[pos] = theta - s.theta
            pos, nc = (pos + 1) % cfg.window, min(nc + 1, cfg.window)
        dtheta = changes[:nc].mean(axis=0) if nc else np.zeros(p)
        if dense:
            M, E = msee_literal(M, E, H, G, W, dtheta)
        else:
            C = H @ M
            V = C - (0.5 * (C @ H.T + W)) @ G.T
            T = G @ V
            M = M - (T + T.T)
            E = E - G @ (H @ E) + dtheta
    new = LinearState(theta, gain, E, M, changes, nc, pos, s.k + 1)
    return new, innov, S, G, denom


class LinearRLSPAAFilter(Likelihoods):
    r"""RLS-PAA with MSEE for any measurement matrix H (see the module).

    Parameters
    ----------
    n_params, n_outputs : int
        p, the number of parameters, and m, the length of z.
    theta : array_like (p,), optional
        Initial parameters (default zeros).
    X_theta0 : array_like (p, p), optional
        Initial MSEE of the parameters (default 0).
    config : RLSPAAConfig, optional
        The options (``msee`` "structured" (central form), "dense" (literal) or "off");
        its fields may be given as keywords, as for :class:`~nnrls.filters.RLSPAAFilter`.

    Examples
    --------
    >>> f = LinearRLSPAAFilter(n_params=2, n_outputs=1, lam1=1.0, F0=100.0)
    >>> for t in range(50):
    ...     H = np.array([[1.0, t / 10]])
    ...     f.step(H @ np.array([0.5, -1.0]), H)
    >>> np.round(f.theta, 3)
    array([ 0.5, -1. ])
    """

    __slots__ = ("_F0", "_M0", "_W", "__dict__", "__weakref__", "_cfg", "_n_resets", "_t",
                 "_theta0")  # fmt: skip

    def __init__(
        self,
        n_params: int,
        n_outputs: int,
        theta: Any = None,
        *,
        X_theta0: Any = None,
        config: RLSPAAConfig | None = None,
        **options: Any,
    ) -> None:
        p, m = check_int("n_params", n_params), check_int("n_outputs", n_outputs)
        self._cfg = cfg = RLSPAAConfig.build(config, **options)
        if cfg.backend != "numpy":
            raise ValueError("LinearRLSPAAFilter runs in numpy only (backend='numpy')")
        self._F0 = as_covariance("F0", cfg.F0, p, definite=True)
        self._W = as_covariance("var_w", cfg.var_w, m)
        self._theta0 = np.zeros(p) if theta is None else as_finite_array("theta", theta, (p,))
        X0 = np.zeros((p, p)) if X_theta0 is None else as_covariance("X_theta0", X_theta0, p)
        self._M0 = None if cfg.msee == "off" else X0
        self._n_resets = 0
        self._start(self._initial())

    def _initial(self) -> LinearState:
        p, cfg = self._theta0.size, self._cfg
        G0 = np.linalg.inv(self._F0) if cfg.anti_windup == "regularized" else self._F0.copy()
        M0 = None if self._M0 is None else self._M0.copy()
        return LinearState(
            self._theta0.copy(), G0, np.zeros(p), M0, np.zeros((cfg.window, p)), 0, 0, 0
        )

    def _start(self, s: LinearState) -> None:
        m, p = self._W.shape[0], self._theta0.size
        t = self._t = Track(s, np.full(m, np.nan))
        t.y, t.S, t.K = np.full(m, np.nan), np.full((m, m), np.nan), np.full((p, m), np.nan)

    def __setattr__(self, name: str, value: Any) -> None:
        guarded_setattr(self, name, value)

    # ------------------------------------------------------------------ views
    z = property(lambda self: read_only(self._t.z, "z"), doc="The last measurement (m,).")
    y = property(lambda self: read_only(self._t.y, "y"), doc="The last innovation (m,).")
    S = property(lambda self: read_only(self._t.S, "S"), doc="Its covariance (m, m).")
    K = property(lambda self: read_only(self._t.K, "K"), doc="The gain matrix G (p, m).")
    config = property(lambda self: self._cfg, doc="The options (:class:`RLSPAAConfig`).")
    dim_x = property(lambda self: self._theta0.size, doc="filterpy's state dimension p.")
    dim_z = property(lambda self: self._W.shape[0], doc="filterpy's measurement dimension m.")
    k = property(lambda self: self._t.state.k, doc="Number of updates made with a measurement.")
    lam1 = property(lambda self: self._cfg.lam1, doc=r"Forgetting factor :math:`\lambda_1`.")
    theta = property(lambda self: read_only(self._t.state.theta, "theta"), doc="Parameters (p,).")
    x = property(lambda self: read_only(self._t.state.theta, "x"), doc="filterpy's state: theta.")
    E = property(lambda self: read_only(self._t.state.E, "E"), doc="Expected error (p,).")
    x_prior = property(lambda self: read_only(self._t.prior.theta, "x_prior"), doc="x, predict.")
    x_post = property(lambda self: read_only(self._t.post.theta, "x_post"), doc="x after update.")

    def _F(self, s: LinearState) -> FloatArray:
        if self._cfg.anti_windup != "regularized":
            return s.gain
        F: FloatArray = np.linalg.inv(s.gain)
        return 0.5 * (F + F.T)

    gain = property(lambda self: read_only(self._F(self._t.state), "gain"),
                    doc="The paper's adaptation gain F, (p, p).")  # fmt: skip

    def _moment(self, s: LinearState, second: bool) -> FloatArray | None:
        if s.M is None:
            return None
        dense = self._cfg.msee == "dense"
        EE = np.outer(s.E, s.E)
        return s.M if dense == second else (s.M + EE if second else s.M - EE)

    def _cov_parts(self) -> Any:
        return self._moment(self._t.state, False)

    def _cov_from(self, parts: Any) -> Any:
        return parts

    P = property(lambda self: self._moment(self._t.state, False),
                 doc="Covariance of the parameter estimate, X_theta - E E^T, (p, p).")  # fmt: skip
    P_prior = property(lambda self: self._moment(self._t.prior, False), doc="P after predict.")
    P_post = property(lambda self: self._moment(self._t.post, False), doc="P after update.")
    X_theta = property(lambda self: self._moment(self._t.state, True),
                       doc="The paper's MSEE X_theta_theta = P + E E^T, (p, p).")  # fmt: skip

    @property
    def W(self) -> Any:
        """Measurement noise covariance Var(w), (m, m); filterpy's R."""
        return read_only(self._W, "W")

    @W.setter
    def W(self, value: Any) -> None:
        self._W = as_covariance("var_w", value, self.dim_z)

    @property
    def R(self) -> Any:
        """filterpy's name for :attr:`W`."""
        return read_only(self._W, "R")

    @R.setter
    def R(self, value: Any) -> None:
        self._W = as_covariance("R", value, self.dim_z)

    # ------------------------------------------------------------------ filter API
    def _check_row(self, z: Any, H: Any) -> tuple[Any, FloatArray]:
        if H is None:
            raise TypeError("H must be given (the measurement matrix of this step)")
        HH = as_finite_array("H", H, (self.dim_z, self.dim_x))
        return (None if z is None else as_finite_array("z", z, (self.dim_z,))), HH

    def predict_measurement(self, H: Any, R: Any = None) -> tuple[FloatArray, FloatArray]:
        """Forecast ``H theta`` and its MSEE ``H X_theta H^T + R``, no state change."""
        _, HH = self._check_row(None, H)
        W = self._W if R is None else as_covariance("R", R, self.dim_z)
        X = self.X_theta
        cov = W.copy() if X is None else HH @ X @ HH.T + W
        return HH @ self._t.state.theta, 0.5 * (cov + cov.T)

    def predict(self) -> None:
        """Time update: :math:`F/\\lambda_1`, or stabilised forgetting of R = F^-1."""
        lam1, s = self._cfg.lam1, self._t.state
        if self._cfg.anti_windup == "regularized":
            gain = lam1 * s.gain + (1.0 - lam1) * np.linalg.inv(self._F0)
        else:
            gain = s.gain / lam1
            if not float(np.trace(gain)) < 1e300:
                self._diverged("the adaptation gain F wound up and would overflow")
                return
        self._t.state = self._t.prior = s._replace(gain=gain)

    def update(self, z: Any, H: Any = None, *, R: Any = None) -> None:
        """Adapt with target z for the measurement matrix H (z=None skips); `R` is the
        noise of this step."""
        t = self._t
        if z is None:
            t.post = t.state
            t.z, t.y, t.ll = np.full(self.dim_z, np.nan), np.full(self.dim_z, np.nan), None
            return
        zz, HH = self._check_row(z, H)
        W = self._W if R is None else as_covariance("R", R, self.dim_z)
        with np.errstate(all="ignore"):
            new, innov, S, G, denom = linear_update(self._t.state, HH, zz, W, self._cfg)
            sums = float(np.sum(innov) + np.sum(S) + np.sum(new.theta) + np.sum(new.E))
        if not (denom > 0 and np.isfinite(denom) and np.isfinite(sums)):
            self._diverged("the denominator, the innovation or the MSEE is not finite")
            return
        t.state = t.post = new
        t.z, t.y, t.S, t.K, t.ll = zz, innov, S, G, None

    def step(self, z: Any, H: Any = None, *, R: Any = None) -> None:
        """:meth:`predict` then :meth:`update` (a refused update undoes the predict)."""
        if z is not None:
            self._check_row(z, H)
        saved = self._t.copy()
        self.predict()
        try:
            self.update(z, H, R=R)
        except (TypeError, ValueError, FilterDivergenceError):
            self._t = saved
            raise

    def _diverged(self, why: str) -> None:
        if self._cfg.on_divergence == "raise":
            raise FilterDivergenceError(
                f"RLS-PAA step refused after {self._t.state.k} updates: {why} (the health check "
                "failed); the filter is left at its last good step"
            )
        import warnings

        warnings.warn(f"RLS-PAA health check failed ({why}); reset", FilterResetWarning, 3)
        self._n_resets += 1
        self._start(self._initial())

    def batch_filter(self, zs: Any, Hs: Any, *, store_gain: bool = False) -> RLSPAABatchResult:
        """Filter whole sequences (see :meth:`RLSPAAFilter.batch_filter`)."""
        return run_batch(self, zs, Hs, store_gain)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """The complete state as plain numpy arrays and scalars (copies)."""
        s, cfg = self._t.state, self._cfg
        out: dict[str, Any] = {"format": LINEAR_FORMAT}
        out.update({k: getattr(cfg, k) for k in ("lam1", "lam2", "window", "msee", "drift",
                                                   "anti_windup", "on_divergence")})  # fmt: skip
        out.update(theta=s.theta.copy(), theta0=self._theta0.copy(), gain=s.gain.copy(),
                   F0=self._F0.copy(), W=self._W.copy(), E=s.E.copy(), changes=s.changes.copy(),
                   M=None if s.M is None else s.M.copy(), n_changes=s.n_changes,
                   change_pos=s.pos, k=s.k)  # fmt: skip
        return out

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; every entry is checked before anything changes."""
        keys = ("theta", "theta0", "gain", "F0", "W", "E", "changes", "M", "k", "n_changes",
                "change_pos")  # fmt: skip
        cfg = options_from_dict(d, keys, LINEAR_FORMAT)
        p, m, w = self.dim_x, self.dim_z, cfg.window
        try:
            shapes = {"theta": (p,), "theta0": (p,), "E": (p,), "changes": (w, p)}
            arrays = {k: as_finite_array(f"state[{k!r}]", d[k], s) for k, s in shapes.items()}
        except TypeError as exc:
            raise ValueError(str(exc)) from exc
        gain = check_matrix("gain", d["gain"], p)
        F0 = check_matrix("F0", d["F0"], p, definite=True)
        W = check_matrix("W", d["W"], m)
        M = None if cfg.msee == "off" else check_matrix("M", d["M"], p)
        ints = [int(check_int_entry(k, d[k], lo, hi)) for k, lo, hi in
                (("n_changes", 0, w), ("change_pos", 0, w - 1), ("k", 0, 2**62))]  # fmt: skip
        self._cfg, self._F0, self._W, self._theta0 = cfg, F0, W, arrays["theta0"]
        self._start(LinearState(arrays["theta"], gain, arrays["E"], M, arrays["changes"], *ints))

    def __repr__(self) -> str:
        scalars = {k: getattr(self, k) for k in ("dim_x", "dim_z", "lam1", "k")}
        return filter_repr(
            self, scalars, {"theta": self._t.state.theta, "gain": self.gain, "W": self._W}
        )
