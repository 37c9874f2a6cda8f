r"""One round of adaptive conformal inference on many leads at once, on arrays.

The step of :class:`~nnrls.predictors.conformal.ConformalCalibrator` (the equations are
stated in :mod:`nnrls.predictors.conformal`): for each scored lead, the miss indicator,
:math:`\alpha_l \leftarrow \alpha_l + \gamma (\alpha - \mathrm{err})`, the score entered
into the lead's window (kept twice: in arrival order, a ring of ``window`` slots, and
sorted, so that the quantile is one read) and the scale of its next forecast. Compiled
by numba when it is installed (the ``fast`` extra; a whole-body frame scores 88 leads or
more, which the interpreter makes a third of the frame's time), else run as it is; the
two give the same numbers (tests hold them to each other and to a literal reference).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._validation import FloatArray

__all__ = ["aci_round"]

try:  # pragma: no cover - depends on the environment
    import numba

    _NUMBA = True
except ImportError:  # pragma: no cover - depends on the environment
    _NUMBA = False


def _aci_round(
    rows: Any, scores: FloatArray, issued: FloatArray, alpha: FloatArray,
    alpha_min: FloatArray, alpha_max: FloatArray, n_scored: Any, n_miss: Any,
    ring: FloatArray, head: Any, count: Any, srt: FloatArray, scales: FloatArray,
    warm_start: FloatArray, par: FloatArray, n_warm: int,
) -> None:  # fmt: skip
    """Score leads `rows` (unique) with squared radii `scores` under the raw blocks and
    the scales `issued` that were in force; update every state array in place.

    `par` is (gamma, target, chi2, max_scale); `ring` (R, window) holds each lead's
    scores in arrival order from ``head`` (no columns when the window is unbounded),
    `srt` (R, capacity) the same ``count`` scores sorted.
    """
    g, target, chi2, cap = par[0], par[1], par[2], par[3]
    window = ring.shape[1]
    for i in range(rows.shape[0]):
        j, s = rows[i], scores[i]
        miss = 1.0 if s > issued[i] * chi2 else 0.0
        a = alpha[j] + g * (target - miss)  # alpha_l <- alpha_l + gamma (alpha - err)
        alpha[j] = a
        alpha_min[j] = min(alpha_min[j], a)
        alpha_max[j] = max(alpha_max[j], a)
        n_scored[j] += 1
        n_miss[j] += int(miss)
        row = srt[j]
        n = count[j]
        if window and n == window:  # the oldest score leaves the window
            old = ring[j, head[j]]
            ring[j, head[j]] = s
            head[j] = (head[j] + 1) % window
            p = np.searchsorted(row[:n], old, side="left")
            row[p : n - 1] = row[p + 1 : n].copy()
            n -= 1
        elif window:
            ring[j, (head[j] + n) % window] = s
        p = np.searchsorted(row[:n], s, side="right")  # as bisect.insort
        row[p + 1 : n + 1] = row[p:n].copy()
        row[p] = s
        n += 1
        count[j] = n
        rank = math.ceil((1.0 - a) * (n + 1))  # 1-based; > n: an infinite radius
        if n < n_warm and a > 0:
            scale = warm_start[j]
        elif rank > n:  # the largest score seen, not an unbounded radius
            scale = min(max(row[n - 1] / chi2, 1.0 / cap), cap)
        elif rank < 1:  # alpha >= 1: an empty set
            scale = 1.0 / cap
        else:
            scale = min(max(row[rank - 1] / chi2, 1.0 / cap), cap)
        scales[j] = scale


aci_round: Any = _aci_round
if _NUMBA:  # pragma: no cover - depends on the environment
    aci_round = numba.njit(cache=True, nogil=True)(_aci_round)
