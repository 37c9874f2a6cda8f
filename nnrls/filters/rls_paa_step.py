r"""The RLS-PAA step of the paper's Kronecker model, for J filters at once (numpy).

This is where the paper's equations are computed (the filter
:class:`~nnrls.filters.RLSPAAFilter` is a thin holder around these pure functions,
and the compiled kernel of :mod:`nnrls.filters.rls_paa_kernel` does the same
arithmetic; the tests hold both to this one). Every array has a leading filter axis
``j`` of length J (one filter is J = 1). With ``n`` features
:math:`\phi` (trailing 1 included), ``m`` outputs and :math:`\Phi = I_m \otimes \phi^T`,
filter j carries

* ``theta`` (m, n): the last layer, :math:`\hat\theta` stored output-major;
* ``gain`` (n, n): the paper's adaptation gain F (eq. update_F), or its inverse
  :math:`R = F^{-1}` with stabilised forgetting (the default, ``information=True``);
* ``N`` (n, n): the MSEE factor, the parameter covariance being
  :math:`P = X_{\tilde\theta\tilde\theta} - E E^T = W \otimes N` (exact for a constant
  W and :math:`X_{\tilde\theta\tilde\theta}(0) = 0`);
* ``E`` (m, n): the expected parameter error :math:`E[\tilde\theta]`;
* ``innov`` (w, m), ``gains`` (w, n): the last :math:`n_w` changes
  :math:`\hat\theta_{i+1} - \hat\theta_i = \tilde x_i K_i^T` (rank one), whose mean is
  the paper's drift estimate :math:`\delta\theta_k`.

The step, in the paper's numbering (:math:`G = I_m \otimes K`, :math:`B = I - K\phi^T`):

.. math::

    \text{(update\_F), time update:}\quad & F \leftarrow F/\lambda_1
        \quad\text{or}\quad R \leftarrow \lambda_1 R + (1-\lambda_1) R_0 \\
    \text{(prediction):}\quad & \hat x(k+1|k) = \Phi\hat\theta, \quad
        \tilde x = z - \Phi\hat\theta \\
    \text{(update\_x):}\quad & X_{\tilde x\tilde x} = \Phi X_{\tilde\theta\tilde\theta}\Phi^T + W
        = (\phi^T N\phi) W + e e^T + W, \quad e = E\phi \\
    \text{(update\_F), measurement:}\quad & K = \frac{F\phi}{1 + \lambda_2\phi^T F\phi}, \quad
        F \leftarrow F - \lambda_2 \frac{F\phi\phi^T F}{1 + \lambda_2\phi^T F\phi}
        \quad (R \leftarrow R + \lambda_2\phi\phi^T,\ K = R^{-1}\phi) \\
    \text{(update\_theta):}\quad & \hat\theta \leftarrow \hat\theta + \tilde x K^T \\
    \text{(expectation of the error):}\quad & E \leftarrow E - e K^T + \delta\theta \\
    \text{(parameter error covariance):}\quad & N \leftarrow B N B^T + K K^T
        = N - (K (N\phi)^T + N\phi K^T) + (\phi^T N\phi + 1) K K^T

The last two are the paper's eq. (parameter-estimation-error-covariance) written for
:math:`X = W\otimes N + E E^T`: its drift terms cancel exactly. K equals the updated
F times :math:`\phi`, so eq. (update_theta) uses :math:`F_{k+1}`, as in Landau's
parameter adaptation algorithms. A step with a noise R = c W of its own (``scale`` c)
keeps the factorisation: :math:`N \leftarrow B N B^T + c K K^T`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv

from .._validation import FloatArray

__all__ = ["GAIN_LIMIT", "KronConstants", "KronState", "StepOutput", "forecast",
    "gain_health", "health", "predict", "update"]  # fmt: skip

#: F may not wind up beyond this trace: the next time update would overflow
GAIN_LIMIT = 1e300


class KronState(NamedTuple):
    """Everything that changes from step to step, for J filters (not changed in place)."""

    theta: FloatArray  #: (J, m, n) parameters
    gain: FloatArray  #: (J, n, n) F, or R = F^-1 in information form
    N: FloatArray | None  #: (J, n, n) MSEE factor; None with the MSEE off
    E: FloatArray | None  #: (J, m, n) expected parameter error
    innov: FloatArray | None  #: (J, w, m) drift window: innovations
    gains: FloatArray | None  #: (J, w, n) drift window: gains
    n_changes: Any  #: (J,) int64, filled slots of the window
    pos: Any  #: (J,) int64, next slot
    k: Any  #: (J,) int64, updates made with a measurement


@dataclass(frozen=True, eq=False)
class KronConstants:
    """What a step needs besides the state (the resolved options)."""

    lam1: float
    lam2: float
    information: bool  #: stabilised forgetting, the gain carried as R = F^-1
    drift: bool  #: include the drift estimate in E
    R0: FloatArray  #: (n, n) the inverse of F0
    muR0: FloatArray  #: (n, n) (1 - lam1) R0, the stabilised forgetting's pull


class StepOutput(NamedTuple):
    """What a measurement update produced besides the new state, per filter."""

    innovation: FloatArray  #: (J, m) a-priori error z - theta phi
    S: FloatArray  #: (J, m, m) its covariance, the a-priori forecast MSEE
    K: FloatArray  #: (J, n) the gain vector (G = I_m kron K)
    denom: FloatArray  #: (J,) the RLS denominator 1 + lam2 phi^T F phi (> 0 if healthy)


def _col(A: FloatArray, v: FloatArray) -> FloatArray:
    """Row by row ``A[j] @ v[j]``: (J, a, b) with (J, b) -> (J, a)."""
    out: FloatArray = np.matvec(A, v)
    return out


def _outer(a: FloatArray, b: FloatArray) -> FloatArray:
    out: FloatArray = a[:, :, None] * b[:, None, :]
    return out


def forecast(
    s: KronState, W: FloatArray, R: FloatArray, phi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    r"""The forecast :math:`\hat x(k+1|k) = \Phi\hat\theta` (eq. prediction) and its MSEE
    :math:`X_{xx} = \Phi X_{\tilde\theta\tilde\theta}\Phi^T + R` (eq. update_x), (J, m) and
    (J, m, m), for features `phi` (J, n) and the noise `R` of this forecast."""
    mean = _col(s.theta, phi)
    if s.N is None or s.E is None:
        return mean, np.array(R)
    qN = np.vecdot(phi, _col(s.N, phi))  # phi^T N phi
    e = _col(s.E, phi)  # E phi
    return mean, qN[:, None, None] * W + _outer(e, e) + R


def predict(s: KronState, c: KronConstants) -> KronState:
    r"""The time update of eq. (update_F): :math:`F/\lambda_1`, or stabilised forgetting."""
    return s._replace(gain=_forget(s.gain, c))


def _forget(gain: FloatArray, c: KronConstants) -> FloatArray:
    if c.information:
        out: FloatArray = c.lam1 * gain + c.muR0  # R <- lam1 R + (1 - lam1) R0
        return out
    return gain / c.lam1  # F <- F / lam1


def _rls_gain(
    gain: FloatArray, phi: FloatArray, c: KronConstants
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """K, the new gain matrix and the denominator, per filter (eq. update_F)."""
    if c.information:
        new = _outer(phi, phi)
        if c.lam2 != 1.0:
            new *= c.lam2
        new += gain  # R' = R + lam2 phi phi^T
        K = np.empty_like(phi)
        for j in range(phi.shape[0]):  # K = R'^-1 phi by Cholesky (NaN if not PD)
            _, K[j], info = dposv(new[j], phi[j])
            if info != 0:
                K[j] = np.nan
        # 1 / (1 + lam2 phi^T F phi) = 1 - lam2 phi^T K: not positive when unhealthy
        return K, new, 1.0 / (1.0 - c.lam2 * np.vecdot(phi, K))
    Fphi = _col(gain, phi)
    denom = 1.0 + c.lam2 * np.vecdot(phi, Fphi)  # 1 + lam2 phi^T F phi
    K = Fphi / denom[:, None]  # K = F phi / (1 + lam2 phi^T F phi)
    new = gain - (c.lam2 / denom)[:, None, None] * _outer(Fphi, Fphi)  # F - lam2 F phi phi^T F / d
    return K, new, denom


def update(
    s: KronState,
    c: KronConstants,
    z: FloatArray,
    phi: FloatArray,
    W: FloatArray,
    R: FloatArray,
    scale: float = 1.0,
    active: Any = None,
    forget: bool = False,
) -> tuple[KronState, StepOutput]:
    """The measurement update of every filter (after the time update if `forget`). Pure.

    `z` (J, m) and `phi` (J, n) are validated and finite; `W` (J, m, m) is the noise the
    MSEE factor carries, `R` the noise of this step (``scale * W``). Filters not
    `active` ((J,) bool, default all) keep their state (forgotten if `forget`).

    With the MSEE on, N, theta and E are rows of one (J, n + 2m, n) array: one product
    with phi gives :math:`N\\phi, \\Phi\\hat\\theta, E\\phi`, and one product of two thin
    factors every update of the three (the new state's are views of it).
    """
    K, gain, denom = _rls_gain(_forget(s.gain, c) if forget else s.gain, phi, c)
    N, E, ib, gb, nc, pos = s.N, s.E, s.innov, s.gains, s.n_changes, s.pos
    if N is None or E is None or ib is None or gb is None:
        innov = z - _col(s.theta, phi)  # x_tilde = z - Phi theta (eq. prediction)
        theta = s.theta + _outer(innov, K)  # theta + x_tilde K^T (update_theta)
        new = KronState(theta, gain, None, None, None, None, nc, pos, s.k + 1)
        return _active(s, new, StepOutput(innov, np.array(R), K, denom), c, active, forget)
    J, m, n = s.theta.shape
    A = _rows(s, J, m, n)  # [N; theta; E]
    h = _col(A, phi)  # [N phi; theta phi; E phi]
    Nphi, e = h[:, :n], h[:, n + m :]  # e = E phi
    innov = z - h[:, n : n + m]  # x_tilde = z - Phi theta (eq. prediction)
    q = np.vecdot(phi, Nphi) + scale  # phi^T N phi + c
    S = q[:, None, None] * W + _outer(e, e)  # X_xx = (phi^T N phi) W + e e^T + R (update_x)
    v = (0.5 * q)[:, None] * K - Nphi  # N' = N + v K^T + K v^T (parameter error covariance)
    w = ib.shape[1] if c.drift else 0
    right = np.empty((J, 2 + w, n))  # rows: K, v, the window's gains
    right[:, 0], right[:, 1] = K, v
    left = np.zeros((J, n + 2 * m, 2 + w))
    left[:, :n, 0], left[:, :n, 1], left[:, n : n + m, 0] = v, K, innov  # theta + x_tilde K^T
    np.negative(e, out=left[:, n + m :, 0])  # E - e K^T (expectation of the error)
    if w:  # the change x_tilde K^T joins the window; dtheta = its mean, added to E
        ib, right[:, 2:] = ib.copy(), gb
        if len(pos) == 1:  # one filter: slices (fancy indexing costs more than the maths)
            p, full = int(pos[0]), min(int(nc[0]) + 1, w)
            ib[:, p], right[:, p + 2] = innov, K
            pos, nc = np.array([(p + 1) % w]), np.array([full])
        else:
            j = np.arange(J)
            ib[j, pos], right[j, pos + 2] = innov, K
            pos, nc = (pos + 1) % w, np.minimum(nc + 1, w)
        gb = right[:, 2:]  # the new window's gains are rows of `right`
        np.divide(ib.transpose(0, 2, 1), nc[:, None, None], out=left[:, n + m :, 2:])
    A = A + left @ right
    new = KronState(A[:, n : n + m], gain, A[:, :n], A[:, n + m :], ib, gb, nc, pos, s.k + 1)
    return _active(s, new, StepOutput(innov, S, K, denom), c, active, forget)


def _rows(s: KronState, J: int, m: int, n: int) -> FloatArray:
    """N, theta and E as one (J, n + 2m, n) array: the one they are views of, or a copy."""
    b: Any = getattr(s.N, "base", None)
    ok = b is not None and s.theta.base is b and getattr(s.E, "base", None) is b
    parts: Any = (s.N, s.theta, s.E)
    return b if ok and b.shape == (J, n + 2 * m, n) else np.concatenate(parts, axis=1)


def _active(
    s: KronState, new: KronState, out: StepOutput, c: KronConstants, active: Any, forget: bool
) -> tuple[KronState, StepOutput]:
    """`new`, with the filters not `active` kept as they were (forgotten if `forget`)."""
    if active is None:
        return new, out
    old = s._replace(gain=_forget(s.gain, c)) if forget else s
    return _keep_inactive(old, new, np.asarray(active, dtype=bool)), out


def _keep_inactive(old: KronState, new: KronState, act: Any) -> KronState:
    """`new` where `act`, else `old` (an unobserved filter keeps its state)."""
    parts: list[Any] = []
    for a, b in zip(new, old, strict=True):
        if a is None:
            parts.append(None)
        else:
            parts.append(np.where(act.reshape((-1,) + (1,) * (a.ndim - 1)), a, b))
    return KronState(*parts)


def gain_health(gain: FloatArray, information: bool, scale: float = 1.0) -> Any:
    """Per filter: whether F (times `scale`: 1 / lam1 before the time update) is still far
    from overflowing (None: all are, as with stabilised forgetting, which keeps F <= F0)."""
    if information:
        return None
    return np.einsum("jii->j", gain) * scale < GAIN_LIMIT  # False for NaN too


def health(new: KronState, out: StepOutput, phi: FloatArray) -> tuple[Any, str]:
    """Per filter: whether the step failed its health check, and the first reason.

    A positive, finite RLS denominator; a finite forecast covariance; a finite next
    forecast at the same features (so a finite innovation and theta); a finite MSEE (N
    phi, E phi). One sum per filter tests them all (a sum is finite only if every term
    is; an overflow of finite terms counts as a failure, and log d is finite only for
    0 < d < inf); the reason is looked for only when a filter failed. Call it under
    ``np.errstate(over, invalid, divide="ignore")``. The compiled kernel checks these and
    the innovation as well.
    """
    d = out.denom
    ahead = _col(new.theta, phi) if new.N is None else _col(_rows(new, *new.theta.shape), phi)
    total = np.log(d) + ahead.sum(axis=1) + out.S.sum(axis=(1, 2))
    if np.isfinite(total.sum()):
        return np.zeros(len(d), dtype=bool), ""
    bad = ~np.isfinite(total)

    def _finite_rows(a: FloatArray) -> Any:  # the sum of each filter's entries is finite
        return np.isfinite(a.reshape(a.shape[0], -1).sum(axis=1))

    checks = [
        ((d > 0.0) & (d < np.inf), "the RLS denominator is not positive and finite"),
        (_finite_rows(out.innovation), "the innovation is not finite (theta or an input is not)"),
        (_finite_rows(out.S), "the forecast covariance is not finite"),
        (_finite_rows(_col(new.theta, phi)), "the next forecast overflows (z is too large)"),
    ]
    why = next((reason for ok, reason in checks if not ok[bad].all()), "")
    return bad, why or "the updated MSEE is not finite (the innovation is too large)"
