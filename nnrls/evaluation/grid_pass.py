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
from typing import TYPE_CHECKING

import numpy as np

from .._validation import FloatArray
from ..data import TrajectorySet
from ..data.windows import input_vector
from ..features import MLPFeatureMap
from ..filters import rls_paa_step as step
from ..predictors.labels import resolve_label

if TYPE_CHECKING:
    from .selection import Adaptation

__all__ = ["grid_msee"]


def grid_msee(
    net: MLPFeatureMap,
    settings: Sequence[Adaptation],
    unit: float,
    trials: TrajectorySet,
    fallback: Callable[[Adaptation], float],
) -> list[float]:
    r"""The held-out MSEE (cm², the complete rows of every trial) of each adaptation
    setting (an :class:`~nnrls.evaluation.selection.Adaptation`: gain, lam1, reset) of
    the semi-adaptable network `net`, run in order over `trials` as
    :func:`~nnrls.evaluation.selection.selected_network_predictor` would with the
    MSEE off: the initial gain :math:`F_0 = g\,u\,I` (`unit` u; :math:`10^{-9}` for
    g = 0), stabilised forgetting. `fallback(setting)` scores a setting the loop's way
    (used for a setting whose filter fails its health check). Settings and labels the
    predictor would refuse are refused (ValueError)."""
    for a in settings:
        if a.reset not in ("trial", "keep"):
            raise ValueError(f"reset must be 'trial' or 'keep', got {a.reset!r}")
        if not (0.0 < a.lam1 <= 1.0 and 0.0 <= a.gain < np.inf):
            raise ValueError(f"lam1 must be in (0, 1] and gain >= 0 and finite, got {a}")
    J, n = len(settings), net.n_features
    leads = np.asarray(net.leads, dtype=np.int64)
    N, M = net.n_past, int(leads.max())
    F0 = np.array([(a.gain if a.gain > 0 else 1e-9) * unit for a in settings])
    R0 = np.eye(n)[None] / F0[:, None, None]  # the information form carries R = F^-1
    # one forgetting factor per filter: the numpy step's arithmetic broadcasts a (J, 1, 1)
    # lam1 where its constants hold a float (the compiled kernel takes a float only)
    lam1 = np.array([float(a.lam1) for a in settings])[:, None, None]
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
    noise = np.zeros((J, m, m))  # W and R: with the MSEE off no step reads them
    for tr in trials:
        label = resolve_label(None, tr.label)  # refused as the predictor refuses it
        if trial_reset.any():  # the filters that reset at a trial start again (the step's
            state = step._keep_inactive(state, fresh, trial_reset)  # own masking helper)
        P = np.asarray(tr.positions, dtype=float)
        T = P.shape[0]
        if T < N + M:
            continue
        seen = np.isfinite(P).all(axis=1)
        starts = np.arange(N - 1, T)  # windows ending at k
        cols = starts[:, None] + np.arange(-N + 1, 1)[None, :]
        # a complete pair: the window ending at k and its targets k + h observed
        ahead = np.minimum(starts[:, None] + leads[None, :], T - 1)
        ok = seen[cols].all(axis=1) & seen[ahead].all(axis=1) & (starts + M < T)
        S = input_vector(np.nan_to_num(P[cols]).reshape(len(starts), 3 * N), label)
        phi, off = net.phi(S), net.offset(S)
        for i, k in enumerate(starts):
            w = i - M  # the window whose last target arrives now (it ends at k - M)
            if w >= 0 and ok[w]:
                z = np.broadcast_to(P[k - M + leads].ravel() - off[w], (J, m))
                x = np.broadcast_to(phi[w], (J, n))
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    state, out = step.update(state, c, z, x, noise, noise, forget=True)
                    failed |= step.health(state, out, x)[0]
            if ok[i]:
                err = P[k + leads].ravel() - (np.matvec(state.theta, phi[i]) + off[i])
                sq += np.einsum("jm,jm->j", err, err)
                count += m
    if not count:  # no complete row: no score, as the loop gives (nothing to fall back on)
        return [float("nan")] * J
    with np.errstate(invalid="ignore", over="ignore"):
        values: FloatArray = 1e4 * sq / count
    scores = [float(v) for v in values]
    for i in np.flatnonzero(failed | ~np.isfinite(values)).tolist():
        scores[i] = fallback(settings[i])
    return scores
