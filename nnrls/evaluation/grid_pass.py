r"""The selection's grid of adaptation settings in one pass: a bank of RLS-PAA filters.

:func:`~nnrls.evaluation.selection.select` scores every adaptation setting of
:data:`~nnrls.evaluation.selection.GRID` (gain, forgetting factor, reset) on a fold's
held-out trials with the MSEE off, where only the mean forecasts count. Those
predictors share everything but their filter: the network's features of each window,
the targets, the frames at which they adapt (a window and its targets observed). So
the grid runs here as one pass over the trials: the features of every window by one
batched forward pass, and one filter per setting in a bank, every filter stepped by the
same pure step function as :class:`~nnrls.filters.RLSPAAFilter` (its forgetting factor
and initial gain per filter), with the same causal protocol as
:meth:`~nnrls.predictors.Predictor.run_trial`: at frame k the window ending at
:math:`k - h_L` adapts (if it and its targets were observed), then the forecast of
frame k is made. A setting whose filter fails its health check is run again on its
own, as a predictor, so that its divergence policy applies exactly as before.

The tests hold :func:`grid_msee` to the loop of predictors, setting by setting.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..data import TrajectorySet
from ..data.windows import input_vector
from ..features import MLPFeatureMap
from ..filters import rls_paa_step as step

__all__ = ["grid_msee"]


def grid_msee(
    net: MLPFeatureMap,
    settings: Sequence[Any],
    unit: float,
    trials: TrajectorySet,
    fallback: Callable[[Any], float],
) -> list[float]:
    r"""The held-out MSEE (cm², the complete rows of every trial) of each adaptation
    setting (an :class:`~nnrls.evaluation.selection.Adaptation`: gain, lam1, reset) of
    the semi-adaptable network `net`, run in order over `trials` as
    :func:`~nnrls.evaluation.selection.selected_network_predictor` would with the
    MSEE off: the initial gain :math:`F_0 = g\,u\,I` (`unit` u; :math:`10^{-9}` for
    g = 0), stabilised forgetting. `fallback(setting)` scores a setting the loop's way
    (used for a setting whose filter fails its health check)."""
    J, n = len(settings), net.n_features
    leads = np.asarray(net.leads, dtype=np.int64)
    N, M = net.n_past, int(leads.max())
    F0 = np.array([(a.gain if a.gain > 0 else 1e-9) * unit for a in settings])
    R0 = np.eye(n)[None] / F0[:, None, None]  # the information form carries R = F^-1
    lam1 = np.array([float(a.lam1) for a in settings])[:, None, None]  # one per filter
    c = step.KronConstants(lam1, 1.0, True, False, R0, (1.0 - lam1) * R0)  # type: ignore[arg-type]
    trial_reset = np.array([a.reset == "trial" for a in settings])
    theta0 = net.initial_theta()
    m = theta0.shape[0]
    zero = np.zeros(J, dtype=np.int64)
    fresh = step.KronState(np.broadcast_to(theta0, (J, m, n)).copy(), R0.copy(), None, None,
                           None, None, zero, zero, zero)  # fmt: skip
    state, failed = fresh, np.zeros(J, dtype=bool)
    sq = np.zeros(J)
    count = 0
    noise = np.zeros((J, m, m))
    for tr in trials:
        if trial_reset.any():
            state = step._keep_inactive(state, fresh, trial_reset)
        P = np.asarray(tr.positions, dtype=float)
        T = P.shape[0]
        if T < N + M:
            continue
        seen = np.isfinite(P).all(axis=1)
        starts = np.arange(N - 1, T)  # windows ending at k
        cols = starts[:, None] + np.arange(-N + 1, 1)[None, :]
        win_ok = seen[cols].all(axis=1)
        S = input_vector(np.nan_to_num(P[cols]).reshape(len(starts), 3 * N), tr.label)
        phi, off = net.phi(S), net.offset(S)
        for i, k in enumerate(starts):
            j = k - M  # the window whose last target arrives now
            if j >= N - 1:
                w = j - (N - 1)
                if win_ok[w] and seen[j + leads].all():
                    z = P[j + leads].ravel() - off[w]
                    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                        new, out = step.update(state, c, np.broadcast_to(z, (J, m)),
                                               np.broadcast_to(phi[w], (J, n)), noise, noise,
                                               forget=True)  # fmt: skip
                        bad, _ = step.health(new, out, np.broadcast_to(phi[w], (J, n)))
                    failed |= bad
                    state = new
            if k + M < T and win_ok[i] and seen[k + leads].all():
                mean = np.matvec(state.theta, phi[i]) + off[i]
                err = P[k + leads].ravel() - mean
                sq += np.einsum("jm,jm->j", err, err)
                count += m
    with np.errstate(invalid="ignore"):
        values: FloatArray = 1e4 * sq / count if count else np.full(J, np.nan)
    out_list = [float(v) for v in values]
    for bad_one in np.flatnonzero(failed | ~np.isfinite(values)).tolist():
        out_list[bad_one] = fallback(settings[bad_one])
    return out_list
