r"""A bank of RLS-PAA filters stepped together: one per joint, stacked arrays.

For a whole body (31 CMU joints at 120 Hz) each joint's last layer has its own filter;
stepping 31 :class:`~nnrls.filters.RLSPAAFilter` objects from Python costs more in call
overhead than in arithmetic. :class:`RLSPAABank` holds the J filters as stacked arrays,
:math:`\theta` (J, m, n), the gain F or its inverse R (J, n, n), and the structured MSEE
(the factor N (J, n, n), the expected error E (J, m, n) and the drift window), and steps
them in one vectorised call with the equations of the single filter (the Kronecker
model, :mod:`nnrls.filters.fused`), for each joint j:

.. math::

    \tilde x_j = z_j - \theta_j\phi_j,\qquad
    K_j = \frac{F_j\phi_j}{1 + \lambda_2\phi_j^T F_j\phi_j}\ \ (\text{or } R_j'^{-1}\phi_j),
    \qquad \theta_j' = \theta_j + \tilde x_j K_j^T,

with the forecast covariance :math:`S_j = (\phi_j^T N_j\phi_j)\,W_j + e_j e_j^T + W_j`,
:math:`e_j = E_j\phi_j`. A joint not observed this frame (``mask[j]`` False) gets the
time update only, as ``RLSPAAFilter.step(None)`` does. It equals J separate filters to
rounding (``tests/filters/test_bank.py``: theta to 1e-12, F and the covariances to 1e-9
relative).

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

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._validation import FloatArray, as_covariance, as_finite_array, reject_complex
from .config import RLSPAAConfig
from .errors import FilterDivergenceError, FilterResetWarning

__all__ = ["BankState", "RLSPAABank", "bank_step"]


@dataclass(frozen=True)
class BankState:
    """The state of a bank (arrays never changed in place: a step makes new ones)."""

    theta: FloatArray  #: (J, m, n)
    gain: FloatArray  #: (J, n, n): F, or R = F^-1 in information form
    N: FloatArray  #: (J, n, n) MSEE factor (zeros with the MSEE off)
    E: FloatArray  #: (J, m, n) expected parameter error
    innov: FloatArray  #: (J, w, m) drift window: innovations
    gains: FloatArray  #: (J, w, n) drift window: gains
    n_changes: FloatArray  #: (J,) filled slots of the window
    pos: FloatArray  #: (J,) next slot
    k: FloatArray  #: (J,) updates made


@dataclass(frozen=True)
class BankConstants:
    """What a bank's step needs besides the state."""

    lam1: float
    lam2: float
    information: bool
    msee: bool
    drift: bool
    R0: FloatArray  #: (n, n) inverse of F0
    W: FloatArray  #: (J, m, m)
    R0_diag: FloatArray | None = None  #: (n,) the diagonal of R0 when R0 is diagonal


@dataclass(frozen=True)
class BankOutput:
    """One step's outputs, per joint."""

    innovation: FloatArray  #: (J, m)
    S: FloatArray  #: (J, m, m)
    K: FloatArray  #: (J, n)
    denom: FloatArray  #: (J,)


def _real_array(name: str, value: Any, shape: tuple[int, ...]) -> FloatArray:
    """`value` as a float array of `shape` (NaN allowed), or a clear error naming it."""
    reject_complex(name, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers of shape {shape}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _outer(a: FloatArray, b: FloatArray) -> FloatArray:
    out: FloatArray = a[:, :, None] * b[:, None, :]
    return out


def bank_step(
    state: BankState, c: BankConstants, z: FloatArray, phi: FloatArray, active: Any
) -> tuple[BankState, BankOutput]:
    """One step of every filter; joints not `active` get the time update only. Pure."""
    J = state.theta.shape[0]
    act = np.asarray(active, dtype=bool)
    phi = np.where(act[:, None], phi, 0.0)  # an unobserved joint learns nothing
    # time update: F / lam1, or R <- lam1 R + (1 - lam1) R0 (on the diagonal only when
    # R0 is diagonal: one pass over the stacked matrices fewer)
    if c.information:
        G = c.lam1 * state.gain
        if c.R0_diag is not None:
            flat = G.reshape(J, -1)
            flat[:, :: G.shape[1] + 1] += (1.0 - c.lam1) * c.R0_diag
        else:
            G += (1.0 - c.lam1) * c.R0
    else:
        G = state.gain / c.lam1
    # innovation z - theta phi, e = E phi, N phi, q_N = phi^T N phi
    col = phi[:, :, None]
    innov = z - (state.theta @ col)[:, :, 0]
    e = (state.E @ col)[:, :, 0]
    Nphi = (state.N @ col)[:, :, 0]
    qN = np.sum(phi * Nphi, axis=1)
    S = qN[:, None, None] * c.W + _outer(e, e) + c.W if c.msee else np.array(c.W)
    # the gain K and the new gain matrix
    if c.information:
        R = G  # a new array: updated in place
        R += _outer(c.lam2 * phi, phi)
        K = np.linalg.solve(R, phi[:, :, None])[:, :, 0]
        q = 1.0 - c.lam2 * np.sum(phi * K, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = np.where(q > 0, 1.0 / q, np.nan)
        G_new = R
    else:
        Fphi = (G @ col)[:, :, 0]
        denom = 1.0 + c.lam2 * np.sum(phi * Fphi, axis=1)
        K = Fphi / denom[:, None]
        G_new = G - (c.lam2 / denom)[:, None, None] * _outer(Fphi, Fphi)
    theta = state.theta + innov[:, :, None] * K[:, None, :]
    N, E = state.N, state.E
    ib, gb, nc, pos = state.innov, state.gains, state.n_changes, state.pos
    if c.msee:
        # N - K (N phi)^T - (N phi) K^T + (q_N + 1) K K^T = N + (K a^T + a K^T),
        # a = (q_N + 1) K / 2 - N phi: a rank-two update, exactly symmetric
        a = (0.5 * (qN + 1.0))[:, None] * K - Nphi
        N = _outer(K, a)
        N += N.transpose(0, 2, 1).copy()
        N += state.N
        if c.drift:
            w = ib.shape[1]
            rows = np.arange(J)
            slot = pos.astype(np.int64)
            ib, gb = ib.copy(), gb.copy()
            ib[rows, slot] = innov
            gb[rows, slot] = K
            pos = (pos + 1) % w
            nc = np.minimum(nc + 1, w)
        E = state.E - e[:, :, None] * K[:, None, :]
        if c.drift:
            filled = (np.arange(ib.shape[1])[None, :] < nc[:, None]) / np.maximum(nc, 1)[:, None]
            E = E + (ib * filled[:, :, None]).transpose(0, 2, 1) @ gb
    if act.all():
        new = BankState(theta, G_new, N, E, ib, gb, nc, pos, state.k + 1)
        return new, BankOutput(innov, S, K, denom)
    a3 = act[:, None, None]
    new = BankState(
        np.where(a3, theta, state.theta),
        np.where(a3, G_new, G),
        np.where(a3, N, state.N),
        np.where(a3, E, state.E),
        np.where(a3, ib, state.innov),
        np.where(a3, gb, state.gains),
        np.where(act, nc, state.n_changes),
        np.where(act, pos, state.pos),
        state.k + act,
    )
    return new, BankOutput(innov, S, K, denom)


def _unobserved_nan(act: Any, *arrays: FloatArray) -> tuple[FloatArray, ...]:
    """The step's outputs with the unobserved joints' rows NaN (nothing was measured)."""
    if act.all():
        return arrays
    return tuple(np.where(act.reshape((-1,) + (1,) * (a.ndim - 1)), a, np.nan) for a in arrays)


def _unhealthy(out: BankOutput, new: BankState, active: Any, msee: bool, phi: FloatArray) -> Any:
    """Per joint: whether the step failed its health checks (only active joints): the
    denominator, the innovation and its covariance, and the next forecast at the same
    features (a finite but enormous measurement must not leave a state whose forecasts
    overflow)."""
    bad = ~(np.isfinite(out.denom) & (out.denom > 0))
    bad |= ~np.isfinite(out.innovation).all(axis=1)
    bad |= ~np.isfinite(out.S).all(axis=(1, 2))
    col = phi[:, :, None]
    ahead = (new.theta @ col)[:, :, 0]
    bad |= ~np.isfinite(ahead * ahead).all(axis=1)
    if msee:
        bad |= ~np.isfinite(np.einsum("jaa->ja", new.N)).all(axis=1)
        e = (new.E @ col)[:, :, 0]
        bad |= ~np.isfinite(e * e).all(axis=1)
    return bad & np.asarray(active, dtype=bool)


class RLSPAABank:
    """J RLS-PAA filters of the Kronecker model stepped together (see the module).

    Parameters
    ----------
    n_filters : int
        J, the number of filters (joints).
    n_features, n_outputs : int
        n and m of every filter.
    theta : array_like, shape (J, m, n) or (m, n), optional
        Initial parameters (zeros by default; one (m, n) is used for every joint).
    config : RLSPAAConfig, optional
        The single filter's options (``msee`` "structured" or "off"; ``var_w`` may be
        (m, m) or (J, m, m)).
    **options
        Fields of :class:`~nnrls.filters.RLSPAAConfig`, replacing those of `config`.

    Attributes
    ----------
    theta : numpy.ndarray, shape (J, m, n)
        The parameters of every filter.
    F : numpy.ndarray, shape (J, n, n)
        The adaptation gains (computed from R in information form).
    W : numpy.ndarray, shape (J, m, m)
        Measurement noise covariances.
    y, S, K : numpy.ndarray or None
        The last step's innovations (J, m), their covariances (J, m, m) and gains (J, n).
    k : numpy.ndarray of int, shape (J,)
        Updates made by each filter.
    """

    def __init__(
        self,
        n_filters: int,
        n_features: int,
        n_outputs: int,
        *,
        theta: Any = None,
        config: RLSPAAConfig | None = None,
        **options: Any,
    ) -> None:
        from .._validation import check_int

        J = check_int("n_filters", n_filters)
        n = check_int("n_features", n_features)
        m = check_int("n_outputs", n_outputs)
        cfg = RLSPAAConfig.build(config, **options)
        if cfg.msee not in ("structured", "off"):
            raise ValueError(f"a bank's msee is 'structured' or 'off', got {cfg.msee!r}")
        self.config = cfg
        self.shape = (J, m, n)
        F0 = as_covariance("F0", cfg.F0, n, definite=True)  # scalar, (n,) or (n, n)
        W_in = np.asarray(cfg.var_w, dtype=float)
        if W_in.ndim == 3:  # one W per filter
            W = as_finite_array("var_w", W_in, (J, m, m))
            for j in range(J):
                as_covariance(f"var_w[{j}]", W[j], m)
        else:
            W = np.broadcast_to(as_covariance("var_w", W_in, m), (J, m, m)).copy()
        self.F0 = F0
        th0: FloatArray
        if theta is None:
            th0 = np.zeros((J, m, n))
        else:
            t = np.asarray(theta, dtype=float)
            th0 = (
                np.broadcast_to(t, (J, m, n)).copy()
                if t.shape == (m, n)
                else as_finite_array("theta", t, (J, m, n))
            )
        self.theta0 = th0
        self.consts = BankConstants(
            cfg.lam1,
            cfg.lam2,
            cfg.anti_windup == "regularized",
            cfg.msee == "structured",
            cfg.drift,
            R0 := np.linalg.inv(F0),
            W,
            np.diag(R0).copy() if np.count_nonzero(R0 - np.diag(np.diag(R0))) == 0 else None,
        )
        self._compiled: Any = None
        self._state: BankState | None = None
        self._bufs: FloatArray = np.zeros((0, 0))
        if cfg.backend == "compiled":
            from .bank_compiled import CompiledBank

            self._compiled = CompiledBank(m, n, cfg.window, self.consts)
        self.state = self._initial()
        self.y: FloatArray | None = None
        self.S: FloatArray | None = None
        self.K: FloatArray | None = None
        self.n_resets = 0

    def _initial(self, state: BankState | None = None, joints: Any = None) -> BankState:
        J, m, n = self.shape
        w = self.config.window
        G0 = self.consts.R0 if self.consts.information else self.F0
        fresh = BankState(
            self.theta0.copy(),
            np.broadcast_to(G0, (J, n, n)).copy(),
            np.zeros((J, n, n)),
            np.zeros((J, m, n)),
            np.zeros((J, w, m)),
            np.zeros((J, w, n)),
            np.zeros(J),
            np.zeros(J),
            np.zeros(J, dtype=np.int64),
        )
        if state is None:
            return fresh
        sel = np.asarray(joints, dtype=bool)
        parts = {}
        for name in BankState.__dataclass_fields__:
            old, new = getattr(state, name), getattr(fresh, name)
            mask = sel.reshape((-1,) + (1,) * (old.ndim - 1))
            parts[name] = np.where(mask, new, old)
        return replace(state, **parts)

    # ------------------------------------------------------------------ views
    @property
    def state(self) -> BankState:
        """The state of every filter (:class:`BankState`; with the compiled backend,
        views of its buffers)."""
        if self._state is None:
            self._state = BankState(**self._compiled.unpack(self._bufs))
        return self._state

    @state.setter
    def state(self, value: BankState) -> None:
        self._state = value
        if self._compiled is not None:
            self._bufs = self._compiled.pack(value)
            self._state = None

    @property
    def theta(self) -> FloatArray:
        return self.state.theta

    @property
    def F(self) -> FloatArray:
        g = self.state.gain
        out: FloatArray = np.linalg.inv(g) if self.consts.information else g
        return out

    @property
    def W(self) -> FloatArray:
        return self.consts.W

    @property
    def k(self) -> Any:
        return self.state.k

    # ------------------------------------------------------------------ filter API
    def _check(self, z: Any, phi: Any, mask: Any) -> tuple[FloatArray, FloatArray, Any]:
        J, m, n = self.shape
        P = _real_array("phi", phi, (J, n))
        Z = _real_array("z", z, (J, m))
        if mask is None:
            act = np.ones(J, dtype=bool)
        else:
            act = np.asarray(mask)
            if act.shape != (J,) or act.dtype != bool:
                raise ValueError(f"mask must be a boolean array of shape ({J},)")
        if not np.isfinite(P[act]).all():
            raise ValueError("phi must be finite for the observed joints (no NaN or inf)")
        if not np.isfinite(Z[act]).all():
            raise ValueError(
                "z must be finite for the observed joints; pass mask= (False for a joint "
                "not observed this frame) rather than a NaN row"
            )
        # unobserved joints: any finite values (they are not used)
        return np.where(act[:, None], Z, 0.0), np.where(act[:, None], P, 0.0), act

    def step(self, z: Any, phi: Any, mask: Any = None) -> None:
        """Predict and update every filter: z (J, m), phi (J, n); `mask` (J,) of bool
        marks the joints observed this frame (the others get the time update only)."""
        Z, P, act = self._check(z, phi, mask)
        if self._compiled is not None and act.all():
            self._compiled_step(Z, P)
            return
        with np.errstate(over="ignore", invalid="ignore"):  # the health check decides
            new, out = bank_step(self.state, self.consts, Z, P, act)
        bad = _unhealthy(out, new, act, self.consts.msee, P)
        if bad.any():
            self._diverged(bad)
            new = self._initial(new, bad)
        self.state = new
        self.y, self.S, self.K = _unobserved_nan(act, out.innovation, out.S, out.K)

    def _compiled_step(self, Z: FloatArray, P: FloatArray) -> None:
        cb = self._compiled
        outs, bad = cb.step(self._bufs, Z, P)
        if bad.any():
            self._diverged(bad)
            fresh = cb.pack(self._initial())
            outs[bad] = fresh[bad]
        self._bufs, self._state = outs, None
        self.y, self.S, self.K = cb.outputs(outs)

    def _diverged(self, bad: Any) -> None:
        """Raise (state unchanged) or warn, by ``on_divergence``; counts the resets."""
        joints = np.flatnonzero(bad).tolist()
        if self.config.on_divergence == "raise":
            raise FilterDivergenceError(
                f"RLS-PAA bank: the step of filters {joints} failed its health check "
                "(denominator, innovation or covariance not finite); the bank is left "
                "at its last good step"
            )
        warnings.warn(
            f"RLS-PAA bank: filters {joints} diverged and were reset",
            FilterResetWarning,
            stacklevel=3,
        )
        self.n_resets += len(joints)

    def predict_measurement(self, phi: Any) -> tuple[FloatArray, FloatArray]:
        """Forecasts (J, m) and their MSEE (J, m, m) for features phi (J, n)."""
        J, _, n = self.shape
        P = as_finite_array("phi", phi, (J, n))
        s = self.state
        col = P[:, :, None]
        mean: FloatArray = (s.theta @ col)[:, :, 0]
        W = self.consts.W
        if not self.consts.msee:
            return mean, W.copy()
        e = (s.E @ col)[:, :, 0]
        qN = np.sum(P * (s.N @ col)[:, :, 0], axis=1)
        cov: FloatArray = qN[:, None, None] * W + _outer(e, e) + W
        if not (np.isfinite(mean).all() and np.isfinite(cov).all()):
            raise ValueError("phi is too large: the forecast or its covariance overflows")
        return mean, cov

    def reset(self) -> None:
        """Every filter back to its initial state."""
        self.state = self._initial()
        self.y = self.S = self.K = None

    def __repr__(self) -> str:
        J, m, n = self.shape
        return f"RLSPAABank(n_filters={J}, n_features={n}, n_outputs={m}, k={self.k.tolist()})"
