r"""The step of :mod:`nnrls.filters.rls_paa_step`, compiled (numba, the ``fast`` extra).

:func:`kron_step` does a whole step (the time update, when asked, and the measurement
update) of J filters on the same (J, ...) arrays as the numpy step, with the same
equations (entry by entry) and the same health check; ``backend="compiled"`` of
:class:`~nnrls.filters.RLSPAAFilter` calls it (the tests hold the two to 1e-12 over
100,000 steps). It reads the state and writes the next one into other arrays
(:class:`Buffers`, reused once nothing can see them).

Every symmetric update is written as a product of two entries of one vector
(``v_i * v_j`` for ``c a a^T``, ``v = sqrt(c) a``), and products are not contracted
into FMAs, so F, R and N stay exactly symmetric however the compiler orders the sums
(an asymmetric F, even by rounding, diverges within a few thousand steps). Stabilised
forgetting needs :math:`K = R^{-1}\phi`, one Cholesky factorisation per step,
:math:`O(n^3/3)`, where the paper's plain forgetting is :math:`O(n^2)`.
"""

from __future__ import annotations

import functools
import math
import sys
from typing import Any

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray
from .rls_paa_step import GAIN_LIMIT, KronConstants, KronState, StepOutput

__all__ = ["BAD_PHI", "BAD_Z", "OK", "UNHEALTHY", "Buffers", "arguments", "available",
           "inputs", "kron_step", "require"]  # fmt: skip

try:  # pragma: no cover - depends on the environment
    import numba

    _NUMBA = True
except ImportError:  # pragma: no cover - depends on the environment
    _NUMBA = False

#: status codes, per filter
OK, BAD_PHI, BAD_Z, UNHEALTHY = 0, 1, 2, 3


def available() -> bool:
    """Whether numba is installed (``pip install 'nnrls[fast]'``)."""
    return _NUMBA


def require() -> None:
    """Raise a clear ImportError when the compiled backend cannot be used."""
    if not _NUMBA:
        raise ImportError(
            "backend='compiled' needs numba: pip install 'nnrls[fast]' (the default "
            "backend='numpy' needs nothing more)"
        )


def _cholesky(A: FloatArray, b: FloatArray, x: FloatArray) -> bool:  # pragma: no cover
    """x = A^-1 b by Cholesky, A = L L^T (rows of L contiguous); False if A is not PD."""
    n = b.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        lj = L[j]
        s = A[j, j]
        for k in range(j):
            s -= lj[k] * lj[k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        lj[j] = d
        inv_d = 1.0 / d
        for i in range(j + 1, n):
            li = L[i]
            s = A[i, j]
            for k in range(j):
                s -= li[k] * lj[k]
            li[j] = s * inv_d
    y = np.empty(n)
    for i in range(n):
        li = L[i]
        s = b[i]
        for k in range(i):
            s -= li[k] * y[k]
        y[i] = s / li[i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


_cholesky_solve: Any = _cholesky
if _NUMBA:  # pragma: no cover - depends on the environment
    _cholesky_solve = numba.njit(cache=True, nogil=True, fastmath={"reassoc", "nsz"})(_cholesky)


def _kron_step(
    theta: FloatArray, gain: FloatArray, N: FloatArray, E: FloatArray,
    ib: FloatArray, gb: FloatArray, nc: Any, pos: Any, k: Any,
    phi: FloatArray, z: FloatArray, active: Any, W: FloatArray, R: FloatArray,
    R0: FloatArray, par: FloatArray, flags: Any,
    theta2: FloatArray, gain2: FloatArray, N2: FloatArray, E2: FloatArray,
    ib2: FloatArray, gb2: FloatArray, nc2: Any, pos2: Any, k2: Any, z2: FloatArray,
    innov: FloatArray, S: FloatArray, K: FloatArray, denom: FloatArray, status: Any,
) -> int:  # fmt: skip  # pragma: no cover - compiled
    """One step of every filter; returns the worst status (0: every filter healthy).

    ``par`` is (lam1, lam2, scale); ``flags`` (information, msee, drift, forget).
    With the MSEE off, N, E and the windows are (J, 0, 0) placeholders.
    """
    J, m, n = theta.shape
    lam1, lam2, scale = par[0], par[1], par[2]
    information, msee, drift, forget = flags[0] != 0, flags[1] != 0, flags[2] != 0, flags[3] != 0
    worst = OK
    for j in range(J):
        status[j] = OK
        denom[j] = math.nan
        th, G, ph, zj = theta[j], gain[j], phi[j], z[j]
        z2[j, :] = zj  # the measurement, kept (filterpy's z)
        th2, G2, Kj, inj, Sj = theta2[j], gain2[j], K[j], innov[j], S[j]
        # ---- time update (update_F): F / lam1, or R <- lam1 R + (1 - lam1) R0
        g = 1.0 / lam1 if forget else 1.0
        mu = 1.0 - lam1 if forget else 0.0
        l1 = lam1 if forget else 1.0
        if not active[j]:
            for a in range(n):
                for b in range(n):
                    G2[a, b] = (l1 * G[a, b] + mu * R0[a, b]) if information else g * G[a, b]
            th2[:, :] = th
            if msee:
                N2[j] = N[j]
                E2[j] = E[j]
                ib2[j] = ib[j]
                gb2[j] = gb[j]
            nc2[j], pos2[j], k2[j] = nc[j], pos[j], k[j]
            inj[:] = math.nan
            Sj[:, :] = math.nan
            Kj[:] = math.nan
            continue
        code = OK  # the inputs: phi, then z, finite and of magnitude at most MAX_MAGNITUDE
        for a in range(n):
            code = code if abs(ph[a]) <= MAX_MAGNITUDE else BAD_PHI
        for a in range(m):
            code = code if code != OK or abs(zj[a]) <= MAX_MAGNITUDE else BAD_Z
        if code != OK:
            status[j] = code
            worst = max(worst, code)
            continue
        # ---- innovation x_tilde = z - theta phi (prediction)
        for a in range(m):
            s = 0.0
            row = th[a]
            for b in range(n):
                s += row[b] * ph[b]
            inj[a] = zj[a] - s
        # ---- e = E phi, N phi, q_N = phi^T N phi; X_xx = q_N W + e e^T + R (update_x)
        e = np.zeros(m)
        Nphi = np.zeros(n)
        qN = 0.0
        if msee:
            Ej, Nj = E[j], N[j]
            for a in range(m):
                s = 0.0
                row = Ej[a]
                for b in range(n):
                    s += row[b] * ph[b]
                e[a] = s
            for a in range(n):
                s = 0.0
                row = Nj[a]
                for b in range(n):
                    s += row[b] * ph[b]
                Nphi[a] = s
                qN += ph[a] * s
        for a in range(m):
            for b in range(m):
                Sj[a, b] = (qN * W[j, a, b] + e[a] * e[b] + R[j, a, b]) if msee else R[j, a, b]
        # ---- the gain K and the new gain matrix (update_F)
        if information:
            # R' = lam1 R + (1 - lam1) R0 + lam2 phi phi^T, then K = R'^-1 phi
            u = math.sqrt(lam2) * ph  # lam2 phi phi^T as u u^T: exactly symmetric
            for a in range(n):
                ua = u[a]
                ga = G[a]
                ra = R0[a]
                for b in range(n):
                    G2[a, b] = (l1 * ga[b] + mu * ra[b]) + ua * u[b]
            if _cholesky_solve(G2, ph, Kj):
                qq = 0.0
                for a in range(n):
                    qq += ph[a] * Kj[a]
                qq = 1.0 - lam2 * qq
                if qq > 0.0:
                    denom[j] = 1.0 / qq
            else:
                Kj[:] = math.nan
        else:
            # F~ = F / lam1; K = F~ phi / (1 + lam2 phi^T F~ phi); F' = F~ - (lam2/d) F~phi F~phi^T
            trace = 0.0
            for a in range(n):
                trace += g * G[a, a]
            if not trace < GAIN_LIMIT:  # the time update would overflow
                status[j] = UNHEALTHY
                worst = max(worst, UNHEALTHY)
                continue
            Fphi = np.empty(n)
            q = 0.0
            for a in range(n):
                s = 0.0
                row = G[a]
                for b in range(n):
                    s += row[b] * ph[b]
                Fphi[a] = g * s
                q += ph[a] * Fphi[a]
            d = 1.0 + lam2 * q
            denom[j] = d
            inv_d = 1.0 / d
            for a in range(n):
                Kj[a] = Fphi[a] * inv_d
            v = math.sqrt(lam2 * inv_d) * Fphi  # as v v^T: exactly symmetric
            for a in range(n):
                va = v[a]
                ga = G[a]
                for b in range(n):
                    G2[a, b] = g * ga[b] - va * v[b]
        # ---- theta' = theta + x_tilde K^T (update_theta), and its next forecast
        ahead = 0.0
        for a in range(m):
            ia = inj[a]
            row = th[a]
            s = 0.0
            for b in range(n):
                th2[a, b] = row[b] + ia * Kj[b]
                s += th2[a, b] * ph[b]
            ahead += s
        c, p = nc[j], pos[j]
        check = 0.0
        if msee:
            Nj, Ej, N2j, E2j = N[j], E[j], N2[j], E2[j]
            ibj, gbj, ib2j, gb2j = ib[j], gb[j], ib2[j], gb2[j]
            w = ibj.shape[0]
            # ---- N' = N - (K Nphi^T + Nphi K^T) + (q_N + scale) K K^T
            kq = math.sqrt(qN + scale) * Kj  # as kq kq^T
            for a in range(n):
                ka = Kj[a]
                na = Nphi[a]
                qa = kq[a]
                row = Nj[a]
                for b in range(n):
                    N2j[a, b] = row[b] - (ka * Nphi[b] + Kj[b] * na) + qa * kq[b]
                check += N2j[a, a]
            # ---- the drift window of the last w changes (x_tilde_r, K_r)
            for r in range(w):
                if drift and r == p:
                    ib2j[r, :] = inj
                    gb2j[r, :] = Kj
                else:
                    ib2j[r, :] = ibj[r]
                    gb2j[r, :] = gbj[r]
            if drift:
                p = (p + 1) % w
                c = min(c + 1, w)
            # ---- E' = E - e K^T + dtheta, dtheta = (1/c) sum_r x_tilde_r K_r^T
            for a in range(m):
                ea = e[a]
                row = Ej[a]
                dst = E2j[a]
                for b in range(n):
                    dst[b] = row[b] - ea * Kj[b]
            if c > 0:
                inv_c = 1.0 / c
                acc = np.zeros(n)
                for a in range(m):
                    acc[:] = 0.0
                    for r in range(c):
                        ia = ib2j[r, a]
                        gr = gb2j[r]
                        for b in range(n):
                            acc[b] += ia * gr[b]
                    dst = E2j[a]
                    for b in range(n):
                        dst[b] += acc[b] * inv_c
            for a in range(m):
                s = 0.0
                row = E2j[a]
                for b in range(n):
                    s += row[b] * ph[b]
                check += s * s
        nc2[j], pos2[j], k2[j] = c, p, k[j] + 1
        # ---- health: as rls_paa_step.health
        dd = denom[j]
        healthy = dd > 0.0 and math.isfinite(dd) and math.isfinite(ahead + check)
        s = 0.0
        for a in range(m):
            s += inj[a]
            for b in range(m):
                s += Sj[a, b]
        if not (healthy and math.isfinite(s)):
            status[j] = UNHEALTHY
            worst = max(worst, UNHEALTHY)
    return worst


kron_step: Any = _kron_step
if _NUMBA:  # pragma: no cover - depends on the environment
    # reassociation lets the sums vectorise; no contraction into FMAs, so that the
    # symmetric updates stay exactly symmetric
    kron_step = numba.njit(cache=True, nogil=True, fastmath={"reassoc", "nsz"})(_kron_step)


@functools.lru_cache(maxsize=64)
def arguments(c: KronConstants, msee: bool, forget: bool, scale: float) -> Any:
    """The kernel's parameters and flags for constants `c` (made once, then reused)."""
    par = np.array([c.lam1, c.lam2, scale])
    flags = np.array([c.information, msee, c.drift, forget], dtype=np.int64)
    return par, flags


class Buffers:
    """The arrays one kernel call writes: a new state and its outputs, for J filters.

    Carved out of one allocation, so that one reference count tells whether anything
    else (a view the user kept, filterpy's Saver) holds any of them: only when
    :meth:`free` may the filter give them to the kernel again. ``args`` are the kernel's
    outputs, ``inputs`` the state's arrays as it reads them (placeholders, MSEE off).
    """

    __slots__ = ("args", "inputs", "out", "owner", "refs", "state", "z")

    def __init__(self, J: int, m: int, n: int, w: int, msee: bool, empty: FloatArray) -> None:
        shapes: list[tuple[int, ...]] = [(m, n), (n, n)]
        shapes += [(n, n), (m, n), (w, m), (w, n)] if msee else []
        shapes += [(m,), (m,), (m, m), (n,), ()]  # z, innovation, S, K, denominator
        ends = np.cumsum([0] + [J * math.prod(sh) for sh in shapes])
        self.owner: Any = np.empty(ends[-1] + 4 * J)
        arrays = [
            self.owner[a:b].reshape(J, *sh)
            for a, b, sh in zip(ends, ends[1:], shapes, strict=False)
        ]
        ints = self.owner[ends[-1] :].view(np.int64)  # n_changes, pos, k, status
        counts = [ints[i * J : (i + 1) * J] for i in range(4)]
        theta, gain, *rest = arrays
        self.state = KronState(theta, gain, *(rest[:4] if msee else [None] * 4), *counts[:3])
        self.out, self.z = StepOutput(*rest[-4:]), rest[-5]
        held = rest[:4] if msee else [empty] * 4
        self.args: tuple[Any, ...] = (theta, gain, *held, *counts[:3], *rest[-5:], counts[3])
        self.inputs = self.args[:9]
        del ints  # what holds the owner from now on: the views above
        self.refs = sys.getrefcount(self.owner)

    def free(self) -> bool:  # nothing but this object holds the arrays
        return sys.getrefcount(self.owner) == self.refs


def inputs(s: KronState, empty: FloatArray) -> tuple[Any, ...]:
    """The state's arrays as :func:`kron_step` reads them."""
    if s.N is None:
        return (s.theta, s.gain, empty, empty, empty, empty, s.n_changes, s.pos, s.k)
    return tuple(s)
