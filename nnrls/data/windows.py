r"""Windows ``(s_k, x(k+1))`` from trajectories, and the paper's smoothing filter.

For history N and horizon M, at every time k with N past and M future positions,

.. math::

    s_k = [p(k-N+1), \dots, p(k), a, 1], \qquad x(k+1) = [p(k+1), \dots, p(k+M)],

positions oldest first, as in the authors' files. More generally the target holds the
positions at lead times :math:`h_1 < \dots < h_L` frames ahead,
:math:`x(k) = [p(k+h_1), \dots, p(k+h_L)]` (:func:`lead_frames`; the paper's 1..M is the
special case, and :func:`leads_from_ms` converts lead times in milliseconds by a frame
rate). This module owns that layout:
:func:`input_vector` builds :math:`s_k` (for one window or a batch), and
:func:`window_positions` and :func:`window_label` read it back; every other module goes
through them. It also owns the rule of when the paper's smoothing filter applies
(:func:`needs_smoothing`, :func:`prepare`).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .._validation import FloatArray, check_int
from .trajectory import Trajectory, TrajectorySet

__all__ = [
    "Leads",
    "Windows",
    "input_vector",
    "lead_frames",
    "lead_ms",
    "leads_from_ms",
    "make_windows",
    "needs_smoothing",
    "prepare",
    "smooth_positions",
    "window_arrays",
    "window_label",
    "window_positions",
]


#: A horizon M (lead times 1..M) or the lead times themselves, in frames.
Leads = int | Sequence[int]


#: The most frames a window or a lead time may span (a million: hours of recording).
MAX_FRAMES = 10**6


def lead_frames(horizon: Leads) -> tuple[int, ...]:
    """The lead times, in frames ahead, of a horizon M (``1..M``) or of a sequence of
    lead times (positive, strictly increasing).

    Examples
    --------
    >>> lead_frames(3)
    (1, 2, 3)
    >>> lead_frames([3, 8, 15])
    (3, 8, 15)
    """
    if isinstance(horizon, (int, np.integer)) and not isinstance(horizon, bool):
        return tuple(range(1, check_int("horizon", int(horizon), maximum=MAX_FRAMES) + 1))
    if isinstance(horizon, (str, bytes)) or not isinstance(horizon, Sequence | np.ndarray):
        raise TypeError(
            f"horizon must be an int M or a sequence of lead times, got {type(horizon).__name__}"
        )
    out = tuple(check_int("leads", v, maximum=MAX_FRAMES) for v in horizon)
    if not out:
        raise ValueError("leads must hold at least one lead time")
    if any(b <= a for a, b in pairwise(out)):
        raise ValueError(f"leads must be strictly increasing, got {list(out)}")
    return out


def leads_from_ms(ms: Iterable[float], fps: float) -> tuple[int, ...]:
    """Lead times in milliseconds as frames at `fps`: the nearest frame, at least 1
    (lead times that fall on the same frame are given once).

    Examples
    --------
    >>> leads_from_ms([100, 250, 500, 1000], 30.0)
    (3, 8, 15, 30)
    >>> leads_from_ms([100, 250, 500, 1000], 120.0)
    (12, 30, 60, 120)
    """
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive frame rate, got {fps}")
    vals = [float(v) for v in ms]
    if not vals or not all(np.isfinite(v) and v > 0 for v in vals):
        raise ValueError(f"lead times must be positive milliseconds, got {vals}")
    each = [max(1, int(np.floor(v * fps / 1000.0 + 0.5))) for v in vals]
    for v, f in zip(vals, each, strict=True):
        if abs(f * 1000.0 / fps - v) > 0.25 * v:
            warnings.warn(
                f"lead time {v:g} ms is {f} frame{'s' if f > 1 else ''} ({f * 1000.0 / fps:.4g} "
                f"ms) at {fps:.6g} fps: the nearest frame, at least 1",
                UserWarning,
                stacklevel=2,
            )
    if len(set(each)) < len(each):
        warnings.warn(
            f"lead times {[f'{v:g}' for v in vals]} ms fall on the frames {each} at {fps:.6g} "
            "fps: those on the same frame are given once",
            UserWarning,
            stacklevel=2,
        )
    return tuple(sorted(set(each)))


def lead_ms(leads: Sequence[int], fps: float | None) -> list[float]:
    """The lead times in milliseconds (NaN without a frame rate), to 0.1 ms.

    >>> lead_ms((3, 8), 30.0)
    [100.0, 266.7]
    """
    if fps is None or not np.isfinite(fps) or fps <= 0:
        return [float("nan")] * len(leads)
    return [round(1000.0 * h / fps, 1) for h in leads]


def input_vector(past: FloatArray, label: float) -> FloatArray:
    r"""The network input :math:`s = [p(k-N+1), \dots, p(k), a, 1]`.

    Parameters
    ----------
    past : numpy.ndarray, shape (..., 3N)
        The N past positions, oldest first, flattened (one window or a batch).
    label : float
        The action label a.

    Returns
    -------
    numpy.ndarray, shape (..., 3N + 2)

    Examples
    --------
    >>> input_vector(np.arange(6.0), 2)
    array([0., 1., 2., 3., 4., 5., 2., 1.])
    >>> input_vector(np.zeros((4, 6)), 1).shape
    (4, 8)
    """
    p = np.asarray(past, dtype=float)
    out = np.empty((*p.shape[:-1], p.shape[-1] + 2))
    out[..., :-2] = p
    out[..., -2] = float(label)
    out[..., -1] = 1.0
    return out


def window_positions(S: FloatArray, n_past: int) -> FloatArray:
    """The past positions of inputs ``S`` (..., 3N+2) as an array (..., N, 3) (a view).

    Examples
    --------
    >>> window_positions(input_vector(np.arange(6.0), 1), 2)[-1]
    array([3., 4., 5.])
    """
    return S[..., : 3 * n_past].reshape(*S.shape[:-1], n_past, 3)


def window_label(S: FloatArray, n_past: int) -> FloatArray:
    """The action labels of inputs ``S`` (..., 3N+2)."""
    out: FloatArray = S[..., 3 * n_past]
    return out


def needs_smoothing(tr: Trajectory) -> bool:
    """Whether the paper's smoothing filter applies to a trajectory.

    It does for the raw files whose data set calls for it (``meta["smooth"]``, the raw
    CMU takes) and that have not been smoothed yet; the authors' processed files come
    smoothed.
    """
    return bool(tr.meta.get("smooth", False)) and not tr.smoothed


def prepare(ts: TrajectorySet) -> TrajectorySet:
    """Apply the paper's smoothing where the data set calls for it (:func:`needs_smoothing`)."""
    out = []
    for tr in ts:
        if needs_smoothing(tr):
            tr = replace(tr, positions=smooth_positions(tr.positions), smoothed=True)
        out.append(tr)
    return TrajectorySet(out, ts.name)


def smooth_positions(positions: FloatArray, weight: float = 0.4) -> FloatArray:
    r"""The paper's smoothing filter, :math:`p_s(k) = 0.6\,p(k-1) + 0.4\,p(k)`.

    The first sample is kept, :math:`p_s(0) = p(0)` (as in the authors' CMU file).

    Examples
    --------
    >>> smooth_positions(np.array([[0.0, 0, 0], [1.0, 1, 1]]))
    array([[0. , 0. , 0. ],
           [0.4, 0.4, 0.4]])
    """
    p = np.asarray(positions, dtype=float)
    out = p.copy()
    out[1:] = (1.0 - weight) * p[:-1] + weight * p[1:]
    return out


@dataclass(frozen=True)
class Windows:
    """Stacked windows of a set of trajectories.

    Attributes
    ----------
    S : numpy.ndarray, shape (rows, 3N + 2)
        Inputs ``[p(k-N+1), ..., p(k), a, 1]``.
    X : numpy.ndarray, shape (rows, 3L)
        Targets ``[p(k+h_1), ..., p(k+h_L)]`` (``[p(k+1), ..., p(k+M)]`` for a horizon).
    trial : numpy.ndarray of int, shape (rows,)
        Index of the row's trajectory in the input sequence.
    time : numpy.ndarray of int, shape (rows,)
        The time index k of the row within its trajectory.
    trial_ids : tuple of str
        The trial ids, indexed by `trial`.
    n_past, horizon : int
        N and the farthest lead time h_L (M for a horizon).
    leads : tuple of int
        The lead times h_1..h_L in frames.
    """

    S: FloatArray
    X: FloatArray
    trial: NDArray[np.int64]
    time: NDArray[np.int64]
    trial_ids: tuple[str, ...]
    n_past: int
    horizon: int
    leads: tuple[int, ...] = ()

    def __len__(self) -> int:
        return int(self.S.shape[0])


def _window_rows(
    positions: FloatArray, label: float, n_past: int, horizon: Leads
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    leads = np.asarray(lead_frames(horizon))
    L, H = leads.size, int(leads[-1])
    T = positions.shape[0]
    rows = T - n_past - H + 1
    if rows <= 0:
        return np.empty((0, 3 * n_past + 2)), np.empty((0, 3 * L)), np.empty(0, np.int64)
    idx = np.arange(rows)[:, None]
    past = positions[idx + np.arange(n_past)].reshape(rows, 3 * n_past)
    fut = positions[idx + n_past - 1 + leads].reshape(rows, 3 * L)
    times = np.arange(rows, dtype=np.int64) + n_past - 1
    keep = np.isfinite(past).all(axis=1) & np.isfinite(fut).all(axis=1)
    if not keep.all():  # windows that touch a missing frame are left out
        past, fut, times = past[keep], fut[keep], times[keep]
    return input_vector(past, label), fut, times


def window_arrays(
    positions: FloatArray, label: float, n_past: int, horizon: Leads
) -> tuple[FloatArray, FloatArray]:
    """Windows of one position sequence: ``S`` (rows, 3N+2) and ``X`` (rows, 3L).

    Windows that touch a missing frame (a NaN row) are left out.
    """
    S, X, _ = _window_rows(positions, label, n_past, horizon)
    return S, X


def make_windows(
    trajectories: Iterable[Trajectory],
    n_past: int = 3,
    horizon: Leads = 3,
    smooth: bool | Literal["auto"] = "auto",
) -> Windows:
    """Build the windows of many trajectories.

    Parameters
    ----------
    trajectories : iterable of Trajectory
    n_past : int
        N (the paper: 3).
    horizon : int or sequence of int
        M (the paper: 3), or the lead times in frames (:func:`lead_frames`).
    smooth : bool or "auto"
        Apply :func:`smooth_positions` first. ``"auto"`` smooths the trajectories whose
        ``meta["smooth"]`` is true and that are not ``smoothed`` already (the raw CMU
        files; the authors' processed files come smoothed).

    Examples
    --------
    >>> tr = Trajectory(np.arange(21.0).reshape(7, 3), label=2, trial_id="t")
    >>> w = make_windows([tr], n_past=3, horizon=3)
    >>> w.S.shape, w.X.shape, w.time.tolist()
    ((2, 11), (2, 9), [2, 3])
    >>> w.S[0].tolist()
    [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 2.0, 1.0]
    >>> make_windows([tr], n_past=2, horizon=[1, 4]).X[0].tolist()
    [6.0, 7.0, 8.0, 15.0, 16.0, 17.0]
    """
    N = check_int("n_past", n_past)
    leads = lead_frames(horizon)
    M = leads[-1]
    if smooth not in (True, False, "auto"):
        raise ValueError(f"smooth must be True, False or 'auto', got {smooth!r}")
    Ss, Xs, trials, times, ids = [], [], [], [], []
    for i, tr in enumerate(trajectories):
        do = needs_smoothing(tr) if smooth == "auto" else bool(smooth)
        pos = smooth_positions(tr.positions) if do else tr.positions
        S, X, t = _window_rows(pos, tr.label, N, leads)
        Ss.append(S)
        Xs.append(X)
        trials.append(np.full(S.shape[0], i, dtype=np.int64))
        times.append(t)
        ids.append(tr.trial_id)
    if not Ss:
        return Windows(
            np.empty((0, 3 * N + 2)),
            np.empty((0, 3 * len(leads))),
            np.empty(0, np.int64),
            np.empty(0, np.int64),
            (),
            N,
            M,
            leads,
        )
    return Windows(
        np.concatenate(Ss),
        np.concatenate(Xs),
        np.concatenate(trials),
        np.concatenate(times),
        tuple(ids),
        N,
        M,
        leads,
    )
