r"""Online calibration of whole-body ellipsoids: adaptive conformal inference per joint.

The whole-body counterpart of :class:`~nnrls.predictors.ConformalPredictor`: a
:class:`BodyConformalPredictor` wraps any :class:`~nnrls.predictors.body.BodyPredictor`,
keeps its means, and scales the 3 x 3 covariance of each joint j and lead time l by a
factor :math:`c_{jl}` that adaptive conformal inference (Gibbs and Candès, NeurIPS 2021)
sets from the squared Mahalanobis radii of the joint's earlier forecasts at that lead,
one :class:`~nnrls.predictors.conformal.ConformalCalibrator` "lead" per (joint, lead).
When :math:`p_j(k)` is observed, the forecast of it made at :math:`k - h_l` is scored
under its raw block (the base's covariance), with the scale that was in force when it
was issued. Per joint, because joints differ (a wrist moves more than a hip, and a
style never seen can move one more than the training data did): offline scales from
training folds cannot know that; the online ones learn it within a trial and keep it
across trials (``reset="keep"``, the default).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from .._validation import FloatArray, check_choice
from .body import BodyForecast, BodyPredictor
from .conformal import ConformalCalibrator, squared_radii

__all__ = ["BodyConformalPredictor", "Radii", "choose_step", "replay_coverage"]


class BodyConformalPredictor(BodyPredictor):
    """A whole-body predictor whose ellipsoids are calibrated online, per joint and lead.

    Parameters
    ----------
    base : BodyPredictor
        Copied: the wrapper owns it (fit it first).
    level : float, default 0.95
        Target coverage of each joint's ellipsoid at each lead time.
    gamma : float, default 0.005
        Step size of adaptive conformal inference, per joint and lead.
    window : int or None, default 1000
        Scores per joint and lead the quantile is taken over.
    reset : {"keep", "trial"}, default "keep"
        Keep the calibration across trials, or restart it at each trial.
    early : int, default 0
        The forecasts of the first `early` frames of every trial are calibrated apart
        from the others (a second calibrator per joint and lead: conformal calibration
        conditional on the phase of the trial, Mondrian style), because the first frames
        of a trial are forecast worse than the rest; 0: one calibration for every frame.

    Examples
    --------
    >>> from nnrls.predictors.body_kinematic import BodyConstantVelocity
    >>> rng = np.random.default_rng(0)
    >>> P = np.cumsum(rng.normal(0, 0.01, (600, 4, 3)), axis=0)
    >>> cv = BodyConstantVelocity(horizon=2, cov=1e-6 * np.eye(6))  # too small: calibrated
    >>> cp = BodyConformalPredictor(cv, gamma=0.02)
    >>> res = cp.run_trial(P)
    >>> cover = cp.calibrator.coverage
    >>> bool(abs(cover.mean() - 0.95) < 0.02), res.covs.shape[1:]
    (True, (4, 2, 3, 3))
    """

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {"reset": ("keep", "trial")}

    def __init__(
        self,
        base: BodyPredictor,
        *,
        level: float = 0.95,
        gamma: float = 0.005,
        window: int | None = 1000,
        reset: Literal["keep", "trial"] = "keep",
        early: int = 0,
    ) -> None:
        if not isinstance(base, BodyPredictor):
            raise TypeError(f"base must be a BodyPredictor, got {type(base).__name__}")
        if isinstance(early, bool) or not isinstance(early, int | np.integer) or early < 0:
            raise ValueError(f"early must be an integer >= 0 (frames), got {early!r}")
        self.early = int(early)
        self._first: int | None = None
        super().__init__(n_past=base.n_past, horizon=base.leads)
        self.base = copy.deepcopy(base)
        self.reset = check_choice("reset", reset, self._choices["reset"])
        ConformalCalibrator(1, level=level, gamma=gamma, window=window)  # options checked
        self._options = {"level": level, "gamma": gamma, "window": window}
        self.calibrator: ConformalCalibrator | None = None
        self.name = base.name
        self.min_history = base.min_history
        self.imputes = base.imputes
        # the forecasts in flight, in slots k % (h_L + 1): their frame (-1: none), means
        # (J, L, 3), raw blocks (J, L, 3, 3), finite blocks, scales in force, phase offset
        self._ring: tuple[np.ndarray, ...] = ()

    def _start(self, label: int, n_joints: int) -> None:
        n = n_joints * self.n_leads * (2 if self.early else 1)  # (phase,) joint, lead
        cal = self.calibrator
        if cal is None or cal.n_leads != n or self.reset == "trial":
            self.calibrator = ConformalCalibrator(n, **self._options)  # type: ignore[arg-type]
        self.base._start(label, n_joints)
        R, J, L = self.horizon + 1, n_joints, self.n_leads
        self._ring = (np.full(R, -1, dtype=np.int64), np.zeros((R, J, L, 3)),
                      np.zeros((R, J, L, 3, 3)), np.zeros((R, J, L), dtype=bool),
                      np.ones((R, J, L)), np.zeros(R, dtype=np.int64))  # fmt: skip
        self._first = None

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        self.base._observe(k, P, seen)
        cal = self.calibrator
        if cal is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        frame, means, blocks, finite, scales, offs = self._ring
        issue = k - self._leads
        slot = issue % len(frame)
        li = np.flatnonzero(frame[slot] == issue)  # leads whose forecast of p(k) was made
        if li.size:  # scored in one solve, under the raw blocks, with the scales issued
            s = slot[li]
            e = P[k] - means[s, :, li]  # (G, J, 3)
            g, j = np.nonzero(finite[s, :, li] & seen[k] & np.isfinite(e).all(axis=2))
            if g.size:
                sg, lg = s[g], li[g]
                d2 = squared_radii(e[g, j], blocks[sg, j, lg])
                cal._update(offs[sg] + j * self.n_leads + lg, d2, scales[sg, j, lg])

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        mean, raw = self.base._forecast(k, P)
        cal = self.calibrator
        if cal is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        self._first = k if self._first is None else self._first
        J, L = raw.shape[:2]
        off = J * L if self.early and k - self._first < self.early else 0  # trial's phase
        scale = cal.scales[off : off + J * L].reshape(J, L)
        frame, means, blocks, finite, scales, offs = self._ring
        r = k % len(frame)
        frame[r], means[r], blocks[r] = k, mean.reshape(J, L, 3), raw
        scales[r], offs[r] = scale, off
        finite[r] = np.isfinite(raw).all(axis=(2, 3))
        return mean, raw * scale[:, :, None, None]

    @property
    def _leads(self) -> np.ndarray:
        return np.asarray(self.leads, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Radii:
    """What the calibration replays of one trial's forecasts (:func:`replay_coverage`):
    the squared Mahalanobis radii `d2` (K, J, L) of the errors under the blocks (NaN
    where not `valid`, (K, J)), at lead times `leads`: a fourteenth of the forecasts'
    memory, so that a selection can keep them for every setting and fold."""

    d2: FloatArray
    valid: np.ndarray
    leads: tuple[int, ...]

    @classmethod
    def of(cls, r: BodyForecast) -> Radii:
        """The radii of forecasts `r`."""
        (K, J), L = r.valid.shape, len(r.leads)
        e = r.errors.reshape(K, J, L, 3)
        d2 = np.full((K, J, L), np.nan)
        d2[r.valid] = squared_radii(e[r.valid].reshape(-1, 3), r.covs[r.valid].reshape(-1, 3, 3)
                                    ).reshape(-1, L)  # fmt: skip
        return cls(d2, r.valid, r.leads)


def replay_coverage(
    runs: Sequence[Sequence[BodyForecast | Radii]],
    gamma: float,
    warm_start: Any = 1.0,
    level: float = 0.95,
    window: int | None = 1000,
    early: int = 0,
    phases: int = 0,
) -> FloatArray:
    """Coverage per lead time that :class:`BodyConformalPredictor` (step `gamma`, `early`)
    would give around forecasts already made by its base: the calibration replayed, each
    forecast scored when its target arrives, h frames after it was issued.

    `runs` are lists of one base's forecasts (or their :class:`Radii`) of consecutive
    trials (the calibration kept across the trials of a run, as ``reset="keep"`` does; a
    new one for each run, e.g. a validation fold); `warm_start` (L,) the base's scale per
    lead. The scores are those of the valid rows (every joint's window and targets
    observed), which are what the wrapper is scored on; a new skeleton restarts the
    calibration, as in the wrapper. The replay is exact on complete data; with missing
    frames it approximates the wrapper, which also learns from the targets of forecasts
    whose window had a gap (under the base's block before it was widened for the gap).
    With `phases` > 0 the result is (2, L): the coverage of the first `phases` frames of
    the trials, and of the others. NaN where there is no valid row (a lead longer than
    every trial, a phase no trial reaches).

    Examples
    --------
    >>> from nnrls.predictors.body_kinematic import BodyConstantVelocity
    >>> rng = np.random.default_rng(0)
    >>> P = np.cumsum(rng.normal(0, 0.01, (800, 3, 3)), axis=0)
    >>> res = BodyConstantVelocity(horizon=2, cov=1e-6 * np.eye(6)).run_trial(P)
    >>> np.round(replay_coverage([[res]], gamma=0.02), 2)
    array([0.95, 0.95])
    """
    leads = runs[0][0].leads
    L = len(leads)
    hits = np.zeros((2, L))
    counts = np.zeros((2, L))
    chi2 = ConformalCalibrator(1, level=level).chi2
    for run in runs:
        cal, J = None, 0
        for r in run:
            if cal is None or r.valid.shape[1] != J:  # a new run, or a new skeleton
                J, n = r.valid.shape[1], (2 if early else 1) * r.valid.shape[1]
                warm = np.tile(np.broadcast_to(np.asarray(warm_start, dtype=float), (L,)), n)
                cal = ConformalCalibrator(n * L, level=level, gamma=gamma, window=window,
                                          warm_start=warm)  # fmt: skip
            x = r if isinstance(r, Radii) else Radii.of(r)
            K, valid, d2 = len(x.valid), x.valid, x.d2
            issued = np.empty((K, J, L))
            off = np.where(np.arange(K) < early, J * L, 0)  # the phase of each forecast
            lead = np.asarray(leads)
            # at row i, the forecasts whose targets arrive with its frame are scored, then
            # it is issued; the last h_L frames of the trial, which have no row, score the
            # last rows' forecasts (the wrapper observes every frame)
            for i in range(K + int(lead.max())):
                li = np.flatnonzero((i - lead >= 0) & (i - lead < K))
                g, j = np.nonzero(valid[i - lead[li]])  # (lead, joint) pairs of valid rows
                if g.size:
                    sg, lg = i - lead[li[g]], li[g]
                    cal._update(off[sg] + j * L + lg, d2[sg, j, lg], issued[sg, j, lg])
                if i < K:
                    issued[i] = cal.scales[off[i] : off[i] + J * L].reshape(J, L)
            inside = (d2 <= issued * chi2) & valid[:, :, None]
            first = np.arange(K) < phases
            for p, part in enumerate((first, ~first)):
                hits[p] += inside[part].sum(axis=(0, 1))
                counts[p] += valid[part].sum()
    with np.errstate(invalid="ignore", divide="ignore"):  # NaN: no scored row there
        out: FloatArray = np.where(counts > 0, hits / np.maximum(counts, 1), np.nan)
        if phases:
            return out
        n = counts.sum(axis=0)
        total: FloatArray = np.where(n > 0, hits.sum(axis=0) / np.maximum(n, 1), np.nan)
    return total


def choose_step(
    runs: Sequence[Sequence[BodyForecast | Radii]], options: Any, warm_start: Any = 1.0,
    level: float = 0.95, phases: int = 0,
) -> tuple[tuple[float, int], dict[tuple[float, int], float]]:  # fmt: skip
    """The ``(gamma, early)`` of `options` whose :func:`replay_coverage` on `runs` comes
    closest to `level` at its worst lead time (and, with `phases`, in its worse phase of
    the trials: the first `phases` frames, or the others), the first of equals; and each
    option's worst gap. A lead or phase without a scored row does not count (its gap is
    unknown, not 0.95); an option with none at all has the gap NaN and comes last."""
    gap: dict[tuple[float, int], float] = {}
    for g, e in options:
        cov = replay_coverage(runs, g, warm_start, level, early=e, phases=phases)
        d = np.abs(cov - level)
        gap[(float(g), int(e))] = float(np.nanmax(d)) if np.isfinite(d).any() else math.nan
    return min(gap, key=lambda o: (math.isnan(gap[o]), gap[o])), gap
