r"""The pure MEKF step (:mod:`nnrls.filters.mekf` holds the filter object).

:func:`jacobian` is the network's output and its Jacobian with respect to the adapted
parameters by back-propagation; :func:`mekf_step` one measurement update of
:class:`MEKFState` under :class:`MEKFConstants`. The equations are in
:mod:`nnrls.filters.mekf`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .._validation import FloatArray
from ..activations import activate, derivative

__all__ = ["Blocks", "MEKFConstants", "MEKFState", "jacobian", "mekf_step"]

Blocks = Literal["tensor", "neuron", "joint"]


@dataclass(frozen=True)
class MEKFConstants:
    """What a step needs besides the state (the frozen layers and the options)."""

    frozen: tuple[FloatArray, ...]  #: (n_out, fan_in + 1) matrices of the frozen layers
    shapes: tuple[tuple[int, int], ...]  #: (n_out, fan_in + 1) of each adapted layer
    activation: str
    out_matrix: FloatArray  #: (m, m): the output is this times the last layer's
    groups: tuple[np.ndarray, ...]  #: (B, d) indices of x: the blocks of P, by size
    p0: float
    lam: float
    R: FloatArray  #: (m, m)
    q: float
    lr: float
    mu_v: float
    mu_p: float
    k_p: int
    multi_epoch: tuple[float, float] | None
    regularized: bool


@dataclass(frozen=True)
class MEKFState:
    """The filter's state (never changed in place)."""

    x: FloatArray  #: (D,) adapted parameters
    P: tuple[FloatArray, ...]  #: (B, d, d) per group
    v: FloatArray  #: (D,) EMA of the step (``has_v``: started)
    P_ema: tuple[FloatArray, ...]
    has_v: bool = False
    has_p: bool = False
    k: int = 0  #: update passes made


def _forward(c: MEKFConstants, x: FloatArray, h: FloatArray) -> tuple[FloatArray, list[Any]]:
    a = h
    for A in c.frozen:
        a = activate(c.activation, A[:, :-1] @ a + A[:, -1])
    cache = []
    i = 0
    last = len(c.shapes) - 1
    for li, (n_out, n_in1) in enumerate(c.shapes):
        A = x[i : i + n_out * n_in1].reshape(n_out, n_in1)
        i += n_out * n_in1
        hext = np.append(a, 1.0)
        z = A @ hext
        a = z if li == last else activate(c.activation, z)
        cache.append((hext, z, a, A))
    return c.out_matrix @ a, cache


def jacobian(c: MEKFConstants, x: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    r"""The output y (m,) and :math:`H = \partial y / \partial x` (m, D) by back-propagation."""
    y, cache = _forward(c, x, h)
    m = y.shape[0]
    blocks = []
    delta = c.out_matrix.copy()  # dy / dz of the last layer, (m, n_out)
    for li in range(len(cache) - 1, -1, -1):
        hext, z, a, A = cache[li]
        if li < len(cache) - 1:
            delta = delta * derivative(c.activation, z, a)[None, :]
        blocks.append((delta[:, :, None] * hext[None, None, :]).reshape(m, -1))
        delta = delta @ A[:, :-1]
    return y, np.concatenate(blocks[::-1], axis=1)


def _pass(
    c: MEKFConstants, s: MEKFState, H: FloatArray, err: FloatArray
) -> tuple[MEKFState, FloatArray]:
    """One EKF update (the multi-epoch strategy may make two)."""
    Hg = [H[:, g].transpose(1, 0, 2) for g in c.groups]  # (B, m, d)
    PHt = [P @ Hb.transpose(0, 2, 1) for P, Hb in zip(s.P, Hg, strict=True)]  # (B, d, m)
    # S = R + sum_b H_b P_b H_b^T
    S = c.R + sum((Hb @ X).sum(axis=0) for Hb, X in zip(Hg, PHt, strict=True))
    L = np.linalg.cholesky(S)  # LinAlgError when S is not positive definite
    Linv = np.linalg.inv(L)
    w = Linv @ err  # S^-1 err = L^-T w
    dx = np.zeros_like(s.x)
    newP = []
    for g, P, X in zip(c.groups, s.P, PHt, strict=True):
        U = Linv @ X.transpose(0, 2, 1)  # L^-1 (P_b H_b^T)^T, (B, m, d)
        dx[g] = w @ U  # K_b err = U_b^T w
        M: FloatArray = P - U.transpose(0, 2, 1) @ U  # P - K H P, exactly symmetric
        if c.q:
            M = M + c.q * np.eye(M.shape[1])
        if c.regularized:  # (lam M^-1 + (1 - lam) / p0 I)^-1 = (lam I + (1-lam)/p0 M)^-1 M
            A = c.lam * np.eye(M.shape[1]) + ((1.0 - c.lam) / c.p0) * M
            M = np.linalg.solve(A, M)
            M = 0.5 * (M + M.transpose(0, 2, 1))
        else:
            M = M / c.lam
        newP.append(M)
    v = c.lr * dx
    has_v = s.has_v
    if c.mu_v > 0.0:
        v = c.mu_v * s.v + (1.0 - c.mu_v) * v if has_v else v
        has_v = True
    k = s.k + 1
    P_out: tuple[FloatArray, ...] = tuple(newP)
    P_ema: tuple[FloatArray, ...] = s.P_ema
    has_p = s.has_p
    if c.mu_p > 0.0 and c.k_p > 0 and k % c.k_p == 0:
        P_ema = (
            tuple(c.mu_p * e + (1.0 - c.mu_p) * p for e, p in zip(s.P_ema, newP, strict=True))
            if has_p
            else tuple(newP)
        )
        P_out, has_p = P_ema, True
    return MEKFState(s.x + v, P_out, v, P_ema, has_v, has_p, k), S


def mekf_step(
    c: MEKFConstants, s: MEKFState, z: FloatArray | None, h: FloatArray
) -> tuple[MEKFState, FloatArray, FloatArray, int]:
    """One step: ``(new state, innovation, S, update passes)``. Pure.

    A missing measurement (z None) changes nothing (the forgetting of MEKF belongs to its
    update).
    """
    y, H = jacobian(c, s.x, h)
    if z is None:
        return s, np.full(y.shape, np.nan), np.full((y.size, y.size), np.nan), 0
    err = z - y
    epochs = 1
    if c.multi_epoch is not None:
        cost = float(np.mean(err * err))
        epochs = 1 if cost < c.multi_epoch[0] else 2 if cost < c.multi_epoch[1] else 0
    S = _innovation_cov(c, s.P, H)  # of the first pass (the prior forecast's)
    for _ in range(epochs):
        s, _ = _pass(c, s, H, err)
    return s, err, S, epochs


def _innovation_cov(c: MEKFConstants, P: Sequence[FloatArray], H: FloatArray) -> FloatArray:
    r""":math:`R + \sum_b H_b P_b H_b^T`."""
    S = np.array(c.R)
    for g, Pg in zip(c.groups, P, strict=True):
        Hb = H[:, g].transpose(1, 0, 2)
        S += (Hb @ (Pg @ Hb.transpose(0, 2, 1))).sum(axis=0)
    return 0.5 * (S + S.T)


def _dense(c: MEKFConstants, P: Sequence[FloatArray]) -> FloatArray:
    D = sum(g.size for g in c.groups)
    out = np.zeros((D, D))
    for g, Pg in zip(c.groups, P, strict=True):
        for b in range(g.shape[0]):
            out[np.ix_(g[b], g[b])] = Pg[b]
    return out


def _groups(shapes: Sequence[tuple[int, int]], blocks: str) -> tuple[np.ndarray, ...]:
    out: list[np.ndarray] = []
    i = 0
    for n_out, n_in1 in shapes:
        idx = np.arange(i, i + n_out * n_in1).reshape(n_out, n_in1)
        i += n_out * n_in1
        if blocks == "neuron":
            out.append(idx)
        elif blocks == "tensor":  # the weight matrix, then the bias vector
            out += [idx[:, :-1].reshape(1, -1), idx[:, -1].reshape(1, -1)]
        else:
            out.append(idx.reshape(1, -1))
    if blocks == "joint":
        out = [np.concatenate([g.ravel() for g in out]).reshape(1, -1)]
    by_size: dict[int, list[np.ndarray]] = {}
    for g in out:
        by_size.setdefault(g.shape[1], []).append(g)
    return tuple(np.concatenate(v, axis=0) for v in by_size.values())
