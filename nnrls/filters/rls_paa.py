r"""RLS-PAA on the last layer of a network, with its MSEE: the paper's filter.

The filter of Cheng, Zhao, Liu and Tomizuka, "Human Motion Prediction using
Semi-adaptable Neural Networks", in filterpy's predict/update vocabulary, for one
filter or J filters stepped together (one per joint: the single filter is the bank of
one). The equations are in :mod:`nnrls.filters.rls_paa_step`, the only place that
computes them in numpy; ``backend="compiled"`` runs the same step compiled
(:mod:`nnrls.filters.rls_paa_kernel`).

Its attributes keep filterpy's names with filterpy's meanings
(:mod:`nnrls.filters.rls_paa_attributes`).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .._validation import (
    MAX_MAGNITUDE,
    FloatArray,
    as_covariance,
    as_finite_array,
    as_finite_vector,
    check_int,
    check_magnitude,
    check_memory,
    reject_non_real,
)
from . import rls_paa_kernel as kernel
from . import rls_paa_step as step
from ._filterpy import (
    RLSPAABatchResult,
    Track,
    filter_repr,
    run_batch,
)
from .config import RLSPAAConfig
from .errors import FilterDivergenceError, FilterResetWarning
from .persistence import kron_from_dict, kron_to_dict
from .rls_paa_attributes import KronAttributes

__all__ = ["RLSPAABank", "RLSPAAFilter"]

_F64, _MAX2 = np.dtype(np.float64), MAX_MAGNITUDE**2


def _real(name: str, value: Any, shape: tuple[int, ...]) -> FloatArray:
    """`value` as a float array of `shape` (NaN allowed), or an error naming it."""
    reject_non_real(name, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape {shape}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


class RLSPAAFilter(KronAttributes):
    r"""RLS-PAA with MSEE for the Kronecker model :math:`\Phi = I_m \otimes \phi^T`.

    Parameters
    ----------
    n_features : int
        Length :math:`n_h` of the feature vector :math:`\phi` (trailing 1 included).
    n_outputs : int
        Number of outputs m (:math:`3M`).
    n_filters : int, optional
        None (the default): one filter, whose arrays are as filterpy's (theta (m, n),
        z (m,), phi (n,)). An int J: J filters stepped together, every array with a
        leading filter axis (theta (J, m, n), z (J, m), phi (J, n)); also spelled
        :class:`RLSPAABank`.
    theta : array_like, optional
        Initial parameters, (m, n) (for every filter) or (J, m, n); default zeros.
    config : RLSPAAConfig, optional
        The options; any of its fields may also be given as a keyword and replaces the
        one in `config`: ``lam1`` (0.998), ``lam2`` (1), ``F0`` (1000, the paper's
        initial gain), ``var_w`` (1e-4; (m, m), or (J, m, m) for J filters),
        ``window`` (10), ``msee`` ("structured" or "off"), ``drift`` (True),
        ``anti_windup`` ("regularized"; None is the paper's plain forgetting),
        ``on_divergence`` ("raise" or "reset"), ``backend`` ("numpy" or "compiled").

    Attributes
    ----------
    theta, gain, x, P, X_theta, E, N, W, R, z, y, S, K, gain_vector, x_prior, P_prior, ...
        Views of the state in filterpy's names with filterpy's meanings; the table is in
        :mod:`nnrls.filters.rls_paa_attributes` (the paper's F is ``gain``). With J
        filters every attribute has the leading filter axis.
    n_resets : int
        Filters reset after a failed health check (``on_divergence="reset"``).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> true = np.array([[1.0, -2.0, 0.5]])
    >>> f = RLSPAAFilter(n_features=3, n_outputs=1, lam1=1.0, var_w=0.01)
    >>> for _ in range(200):
    ...     phi = np.append(rng.normal(size=2), 1.0)
    ...     f.predict()
    ...     f.update(true @ phi + 0.1 * rng.normal(size=1), phi)
    >>> np.round(f.theta, 1)
    array([[ 1. , -2. ,  0.5]])
    >>> mean, cov = f.predict_measurement(np.array([0.0, 0.0, 1.0]))
    >>> cov.shape
    (1, 1)
    """

    __slots__ = ("_F0", "_J", "_W", "__dict__", "__weakref__", "_axis", "_c", "_config", "_empty",
                 "_m", "_n", "_n_resets", "_ones", "_shapes", "_t", "_theta0")  # fmt: skip

    def __init__(
        self,
        n_features: int,
        n_outputs: int,
        n_filters: int | None = None,
        *,
        theta: Any = None,
        config: RLSPAAConfig | None = None,
        **options: Any,
    ) -> None:
        n = check_int("n_features", n_features)
        m = check_int("n_outputs", n_outputs)
        J = 1 if n_filters is None else check_int("n_filters", n_filters)
        if "X_theta0" in options:
            raise TypeError("X_theta0 (a given initial MSEE) is LinearRLSPAAFilter's; "
                            "RLSPAAFilter's MSEE starts at 0 (P = W kron N, N = 0)")  # fmt: skip
        cfg = RLSPAAConfig.build(config, **options)
        check_memory("RLSPAAFilter", J * (3 * n * n + 2 * m * n + cfg.window * (m + n) + m * m))
        if cfg.msee not in ("structured", "off"):
            raise ValueError(
                f"RLSPAAFilter's msee is 'structured' or 'off', got {cfg.msee!r}; the dense "
                "literal MSEE (and a given X_theta0) is LinearRLSPAAFilter's"
            )
        if cfg.backend == "compiled":
            kernel.require()
        if cfg.lam2 == 0.0:
            warnings.warn(
                "lam2=0 is a constant gain K = F phi: the step is stable only while "
                "phi^T F phi < 2 (for F0 = c I: c |phi|^2 < 2); the health checks catch "
                "only an overflow, so choose F0 accordingly",
                UserWarning,
                stacklevel=2,
            )
        self._n, self._m, self._J, self._axis = n, m, J, n_filters is not None
        self._F0 = as_covariance("F0", cfg.F0, n, definite=True)
        R0 = np.linalg.inv(self._F0)
        self._W = self._check_W("var_w", cfg.var_w)
        if theta is None:
            self._theta0 = np.zeros((J, m, n))
        else:
            t = _real("theta", theta, np.shape(theta))
            shape = (J, m, n) if t.shape == (J, m, n) and self._axis else (m, n)
            th0: Any = as_finite_array("theta", t, shape)
            self._theta0 = np.broadcast_to(th0, (J, m, n)).copy()
        self._config = cfg
        self._c = self._constants(cfg, 0.5 * (R0 + R0.T))
        self._ones = np.ones(J, dtype=bool)
        self._empty = np.zeros((J, 0, 0))
        self._shapes = ((J, m), (J, n)) if self._axis else ((m,), (n,))  # z's and phi's
        self._n_resets = 0
        self._start(self._initial())

    # ------------------------------------------------------------------ construction
    def _initial(self, joints: Any = None, state: step.KronState | None = None) -> step.KronState:
        """The initial state (of the `joints` only, the others from `state`)."""
        J, m, n, w = self._J, self._m, self._n, self._config.window
        G0 = self._c.R0 if self._c.information else self._F0
        msee = self._config.msee == "structured"

        def zeros(*shape: int) -> FloatArray | None:
            return np.zeros((J, *shape)) if msee else None

        count = np.zeros(J, dtype=np.int64)
        fresh = step.KronState(
            self._theta0.copy(), np.broadcast_to(G0, (J, n, n)).copy(), zeros(n, n),
            zeros(m, n), zeros(w, m), zeros(w, n), count, count.copy(), count.copy(),
        )  # fmt: skip
        if state is None:
            return fresh
        return step._keep_inactive(state, fresh, np.asarray(joints, dtype=bool))

    # ------------------------------------------------------------------ state keeping
    def _start(self, state: step.KronState) -> None:
        self._t = Track(state, np.full((self._J, self._m), np.nan))

    def _diverged(self, bad: Any, why: str) -> bool:
        """The divergence policy: raise (state untouched), or reset the failed filters."""
        which = f"filters {np.flatnonzero(bad).tolist()}" if self._axis else "the filter"
        k = int(self._t.state.k.max())
        if self._config.on_divergence == "raise":
            raise FilterDivergenceError(
                f"RLS-PAA step refused for {which} after {k} updates: {why} (the health "
                "check failed). The state is left at its last good step. Plain forgetting "
                "(anti_windup=None, the paper's algorithm) winds up in directions the data "
                "do not excite; the default anti_windup='regularized' keeps F <= F0, and "
                "on_divergence='reset' restarts instead of raising"
            )
        why = f"RLS-PAA health check failed for {which} after {k} updates ({why}); reset"
        warnings.warn(f"{why} to the initial state", FilterResetWarning, stacklevel=4)
        self._n_resets += int(np.count_nonzero(bad))
        return True

    # ------------------------------------------------------------------ inputs
    def _inputs(self, z: Any, phi: Any, mask: Any) -> tuple[FloatArray, FloatArray, Any]:
        """Validated z (J, m), phi (J, n) and the active filters (J,) (or None: all).

        Every observed entry must be finite with magnitude at most MAX_MAGNITUDE; the usual
        call (float64 arrays, all observed) by two dot products, or by the compiled kernel."""
        if mask is None and type(z) is np.ndarray and type(phi) is np.ndarray:  # the usual call
            zs, ps = self._shapes  # (a float64 array's dtype is numpy's one instance)
            fit = z.dtype is _F64 is phi.dtype and z.shape == zs and phi.shape == ps
            by_kernel = self._config.backend == "compiled"  # values: the kernel, or two dots
            if fit and (by_kernel or np.vdot(z, z) + np.vdot(phi, phi) <= _MAX2):
                return (z, phi, None) if self._axis else (z[None], phi[None], None)
        J, m, n = self._J, self._m, self._n
        if phi is None:
            raise TypeError(f"phi must be given (the features of this step, {n} values)")
        if isinstance(phi, (int, float, complex, np.number)):
            raise TypeError(
                f"phi (the second argument) must be the {n} features of this step, got "
                f"{phi!r}; give the noise of this step by keyword: update(z, phi, R=...)"
            )
        if not self._axis:
            if mask is not None:
                raise TypeError(
                    "the third argument is mask, for J filters (n_filters=J) only; give the "
                    "noise of this step by keyword, update(z, phi, R=...), and a missing "
                    "measurement as z=None"
                )
            zz = as_finite_vector("z", z, m, copy=False)
            pp = as_finite_vector("phi", phi, n, copy=False)
            return zz.reshape(1, m), pp.reshape(1, n), None
        P, Z = _real("phi", phi, (J, n)), _real("z", z, (J, m))
        act = np.ones(J, dtype=bool)
        if mask is not None:
            act = np.asarray(mask)
            if act.shape != (J,) or act.dtype != bool:
                raise ValueError(f"mask must be a boolean array of shape ({J},)")
        if not np.isfinite(P[act]).all():
            raise ValueError("phi must be finite for the observed filters (no NaN or inf)")
        if not np.isfinite(Z[act]).all():
            raise ValueError(
                "z must be finite for the observed filters; pass mask= (False for a filter "
                "not observed this frame) rather than a NaN row"
            )
        check_magnitude("phi", P[act])
        check_magnitude("z", Z[act])
        if act.all():
            return Z, P, None
        return np.where(act[:, None], Z, 0.0), np.where(act[:, None], P, 0.0), act

    def _noise(self, R: Any) -> tuple[FloatArray, float]:
        """This step's noise R (J, m, m) and its scale c (R = c W, which keeps P = W kron N)."""
        RR = self._check_W("R", R)
        if self._t.state.N is None:
            return RR, 1.0
        c = float(np.trace(RR[0]) / max(np.trace(self._W[0]), 1e-300))
        if not np.allclose(RR, c * self._W, rtol=1e-12, atol=0.0):
            raise ValueError(
                "R must be a multiple c W of the filter's W for this step (the MSEE keeps "
                "P = W kron N); set f.W for a new noise, or use LinearRLSPAAFilter, whose "
                "central MSEE takes any R"
            )
        return RR, c

    def _check_row(self, z: Any, phi: Any) -> tuple[Any, Any]:
        zz, pp, _ = self._inputs(np.zeros(self.z.shape) if z is None else z, phi, None)
        return None if z is None else zz if self._axis else zz[0], pp if self._axis else pp[0]

    # ------------------------------------------------------------------ filter API
    def predict_measurement(self, phi: Any, R: Any = None) -> tuple[FloatArray, FloatArray]:
        """Forecast :math:`\\hat x(k+1|k) = \\Phi\\theta` and its MSEE, no state change.

        Parameters
        ----------
        phi : array_like, shape (n,) (or (J, n))
            Features of the current input.
        R : optional
            Noise covariance of this forecast (default :attr:`W`).

        Returns
        -------
        mean : numpy.ndarray, shape (m,) (or (J, m))
        cov : numpy.ndarray, shape (m, m) (or (J, m, m))
            :math:`X_{xx}(k+1|k) = \\Phi X_{\\tilde\\theta\\tilde\\theta} \\Phi^T + R`
            (eq. update_x).
        """
        J, n, shape = self._J, self._n, self._shapes[1]
        ok = type(phi) is np.ndarray and phi.dtype is _F64 and phi.shape == shape
        P = phi if ok and np.vdot(phi, phi) <= _MAX2 else as_finite_array("phi", phi, shape)
        P = P.reshape(J, n)
        RR = self._W if R is None else self._check_W("R", R)
        with np.errstate(over="ignore", invalid="ignore"):
            mean, cov = step.forecast(self._t.state, self._W, RR, P)
            ok = np.isfinite(mean.sum() + cov.sum())
        if not ok:
            raise FilterDivergenceError(
                "the forecast or its covariance at this phi is not finite (it overflows): the "
                "state or phi is too large"
            )
        return (mean, cov) if self._axis else (mean[0], cov[0])

    def predict(self) -> None:
        """Time update (eq. update_F): :math:`F \\leftarrow F/\\lambda_1`, or stabilised."""
        state = step.predict(self._t.state, self._c)
        ok = step.gain_health(state.gain, self._c.information)
        if ok is not None and not ok.all():
            self._diverged(~ok, "the adaptation gain F wound up and would overflow")
            state = self._initial(~ok, state)
        t = self._t
        t.state = t.prior = t.prior_of = state
        t.buf = t.prev = None  # `state` shares arrays with the buffers: never reuse them

    def update(self, z: Any, phi: Any = None, mask: Any = None, *, R: Any = None) -> None:
        """Measurement update with target z for features phi; ``z=None`` skips.

        A missing measurement adapts nothing. `R`, if given, is the noise of this step
        (a multiple of W). `mask` ((J,) bool, J filters only) marks the filters
        observed this step. Any invalid argument raises before the state changes.
        """
        if z is None:
            t = self._t
            t.post, t.out, t.ll, t.z = t.state, None, None, np.full((self._J, self._m), np.nan)
            return
        zz, pp, act = self._inputs(z, phi, mask)
        RR, c = (self._W, 1.0) if R is None else self._noise(R)
        self._measure(zz, pp, act, RR, c, forget=False)

    def step(self, z: Any, phi: Any = None, mask: Any = None, *, R: Any = None) -> None:
        """:meth:`predict` then :meth:`update` (one call: the compiled backend fuses them)."""
        if z is None:
            self.predict()
            self.update(None)
            return
        zz, pp, act = self._inputs(z, phi, mask)
        RR, c = (self._W, 1.0) if R is None else self._noise(R)
        self._measure(zz, pp, act, RR, c, forget=True)

    def _measure(
        self, z: FloatArray, phi: FloatArray, act: Any, R: FloatArray, c: float, forget: bool
    ) -> None:
        """The step on validated inputs; nothing changes before it is known to be good."""
        t = self._t
        if self._config.backend == "compiled":  # the kernel, into spare buffers
            pool, old, buf, msee = t.pool, t.state, t.buf, t.state.N is not None
            b = pool.pop() if pool and pool[-1].free() else kernel.Buffers(self._J, self._m,
                self._n, self._config.window, msee, self._empty)  # fmt: skip
            worst = kernel.kron_step(
                *(buf.inputs if buf is not None and buf.state is old else kernel.inputs(old,
                  self._empty)), phi, z, self._ones if act is None else act, self._W, R,
                self._c.R0, *kernel.arguments(self._c, msee, forget, c), *b.args)  # fmt: skip
            if worst == kernel.OK:
                if forget:  # the prior is made from `old` when read; spare buffers before it
                    if t.prev is not None and len(pool) < 2:
                        pool.append(t.prev)
                    t.prior, t.prior_of = None, old
                t.prev, t.buf, t.state, t.post = buf, b, b.state, b.state
                t.out, t.z, t.ll = b.out, b.z, None
                return
            pool.append(b)  # unhealthy: the numpy step below reports or resets the filter
            if worst != kernel.UNHEALTHY:  # the values the fast path leaves to the kernel
                name = "phi" if worst == kernel.BAD_PHI else "z"
                raise ValueError(f"{name} must be finite of magnitude at most 1e30 (no NaN)")
        prior = old = t.state
        fused = forget  # the time update inside the step (the prior made when read)
        if forget:  # plain forgetting's wind-up check of F / lam1
            ok = step.gain_health(old.gain, self._c.information, 1.0 / self._c.lam1)
            if ok is not None and not ok.all():
                self._diverged(~ok, "the adaptation gain F wound up and would overflow")
                prior, fused = self._initial(~ok, step.predict(old, self._c)), False
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            new, out = step.update(prior, self._c, z, phi, self._W, R, c, act, fused)
            bad, why = step.health(new, out, phi)
        if act is not None:
            bad &= act
            out = step.StepOutput(*[np.where(act.reshape((-1,) + (1,) * (a.ndim - 1)), a, np.nan)
                                    for a in out])  # fmt: skip
        if bad.any():
            self._diverged(bad, why)  # raises with the state untouched, or resets
            new = self._initial(bad, new)
        if forget:
            t.prior, t.prior_of = (None, old) if fused else (prior, prior)
        t.state, t.post, t.out, t.z, t.ll = new, new, out, z.copy(), None
        t.buf = t.prev = None  # `new` may share arrays with them

    def batch_filter(self, zs: Any, phis: Any, *, store_gain: bool = False) -> RLSPAABatchResult:
        """Filter whole sequences: ``zs`` (T, m) (rows may be None), ``phis`` (T, n).

        Returns the frozen :class:`~nnrls.filters.RLSPAABatchResult` (forecasts,
        their covariances, innovations, ...), which unpacks as filterpy's
        ``means, covariances, means_p, covariances_p``.

        Examples
        --------
        >>> f = RLSPAAFilter(n_features=2, n_outputs=1, lam1=1.0)
        >>> res = f.batch_filter(np.ones((5, 1)), np.ones((5, 2)))
        >>> res.forecasts.shape, res.forecast_covariances.shape
        ((5, 1), (5, 1, 1))
        >>> means, covariances, means_p, covariances_p = res
        >>> means.shape, covariances.shape
        ((5, 2), (5, 2, 2))
        """
        return run_batch(self, zs, phis, store_gain)

    def reset(self) -> None:
        """Every filter back to its initial state."""
        self._start(self._initial())

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """The complete state as plain numpy arrays and scalars (copies)."""
        return kron_to_dict(self._t.state, self._config, self._F0, self._theta0, self._W)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (or migrate one of format ``nnrls-rlspaa-3``).

        Every entry is checked before anything is assigned, so a bad state raises
        ValueError and leaves the filter as it was; the filter then continues
        bit-identically.
        """
        cfg, F0, theta0, W, st = kron_from_dict(state, self.shape, self._axis)
        cfg = cfg.replace(backend=self._config.backend, F0=F0, var_w=W if self._axis else W[0])
        R0 = np.linalg.inv(F0)
        self._config, self._c, self._F0, self._W = (
            cfg, self._constants(cfg, 0.5 * (R0 + R0.T)), F0, W)  # fmt: skip
        self._theta0 = np.asarray(theta0, dtype=float)
        self._start(st)

    def __repr__(self) -> str:
        scalars = ("n_features", "n_outputs", "n_filters", "lam1", "lam2", "window", "msee",
                   "anti_windup", "k")  # fmt: skip
        arrays = {name: getattr(self, name) for name in ("theta", "gain", "W", "E", "y", "S")}
        return filter_repr(self, {n: getattr(self, n) for n in scalars}, arrays)


class RLSPAABank(RLSPAAFilter):
    """J RLS-PAA filters stepped together: ``RLSPAAFilter(n, m, n_filters=J)``.

    The same class (the same step, state and attributes), spelled with the number of
    filters first: ``RLSPAABank(J, n_features, n_outputs, ...)``.

    Examples
    --------
    >>> bank = RLSPAABank(5, 4, 3, var_w=1e-3)
    >>> g = np.random.default_rng(0)
    >>> for _ in range(20):
    ...     phi = np.abs(g.normal(size=(5, 4)))
    ...     bank.step(phi @ np.ones((4, 3)), phi)
    >>> bank.theta.shape, bank.k.tolist()
    ((5, 3, 4), [20, 20, 20, 20, 20])
    >>> mean, cov = bank.predict_measurement(np.ones((5, 4)))
    >>> mean.shape, cov.shape
    ((5, 3), (5, 3, 3))
    """

    __slots__ = ()

    def __init__(self, n_filters: int, n_features: int, n_outputs: int, **kwargs: Any) -> None:
        super().__init__(n_features, n_outputs, check_int("n_filters", n_filters), **kwargs)
