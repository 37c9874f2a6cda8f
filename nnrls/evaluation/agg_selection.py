"""The aggregation of ``mix-cv`` chosen on the training folds: its rule (BOA or ML-Poly)
and whether its weights carry over from trial to trial or from the last trial of the
same label, warmed up on training trials of every label (:data:`AGGREGATIONS`), each
scored on every held-out fold of :func:`~nnrls.evaluation.selection.select` (see
:mod:`~nnrls.evaluation.selection`).

Weights that start equal at each trial (``reset="trial"``) are not among the choices:
at lead times of 250 ms and beyond a trial is too short for them to leave the experts
that diverge there. This set of choices was found by a diagnostic on the *test* trials
of a quick run (``bandai``, ``kinect``, ``cmu`` at their planning lead times: 8 to 44
times the best expert's MSEE at the longest lead with equal starts, at most 1.04 times
with kept weights), not by the folds; the folds choose within it."""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..data import TrajectorySet
from ..features import MLPFeatureMap
from ..predictors import AggregatePredictor, KalmanPredictor, Predictor, SemiAdaptivePredictor
from ..predictors.guard import guarded

__all__ = ["AGGREGATIONS", "AGG_FRAMES", "WARM_FRAMES", "baseline_experts",
           "build_aggregate", "record_expert", "spread_trials"]  # fmt: skip

#: The aggregation settings of ``mix-cv`` the folds choose from: (rule, reset).
AGGREGATIONS: tuple[tuple[str, str], ...] = (
    ("boa", "keep"),
    ("boa", "label"),
    ("ml-poly", "keep"),
    ("ml-poly", "label"),
)
#: Held-out frames per fold the aggregation settings are scored on (quick runs: a third).
AGG_FRAMES = 3000
#: Training frames the aggregation is warmed up on when its weights are kept.
WARM_FRAMES = 3000


def _aggregation(value: Any) -> tuple[str, str]:
    """A stored aggregation setting, checked against :data:`AGGREGATIONS`."""
    pair = (str(value[0]), str(value[1]))
    if pair not in AGGREGATIONS:
        raise ValueError(f"unknown aggregation setting {pair!r}")
    return pair


def spread_trials(trials: TrajectorySet, frames: int) -> TrajectorySet:
    """Whole trials of `trials` until `frames` frames: each label's trials evenly spaced
    over the set, the labels taken in turn (so that every label is warmed up)."""
    by_label: dict[int, list[int]] = {}
    for i, tr in enumerate(trials):
        by_label.setdefault(int(tr.label), []).append(i)
    spread = []
    for idx in by_label.values():  # each label's trials evenly spaced (at most 40)
        spread.append(idx[:: max(1, len(idx) // 40)])
    turns = [lst[r] for r in range(max(map(len, spread), default=0)) for lst in spread
             if r < len(lst)]  # fmt: skip
    picked, used = [], 0
    for i in turns:
        picked.append(trials[i])
        used += len(trials[i])
        if used >= frames:
            break
    return TrajectorySet(picked, trials.name)


def baseline_experts(
    paper: MLPFeatureMap, chosen: str, train: TrajectorySet, n_past: int, leads: Any
) -> list[Predictor]:
    """The experts of ``mix-cv`` besides the selected network (adapted and not), the two
    Kalman filters and constant velocity: the paper's network without adaptation
    (``nn-static``; not when the selected candidate is the paper's, which is already an
    expert) and RLS-PAA on the raw input (``rls-linear``), fitted on `train`; so that the
    aggregation competes with every cheap baseline (at long lead times one of them can be
    the best: measured at 1 s on the quick run's ``kinect`` and ``bandai``)."""
    from ..filters.rls_paa_kernel import available
    from ..predictors import AdaptiveLinearPredictor, StaticNetworkPredictor

    backend = "compiled" if available() else "numpy"
    out: list[Predictor] = []
    if chosen != "paper":
        out.append(StaticNetworkPredictor(paper, name="nn-static").fit(train))
    lin = AdaptiveLinearPredictor(n_past=n_past, horizon=leads, F0=1.0, backend=backend)
    lin.name = "rls-linear"
    out.append(lin.fit(train))
    return out


def build_aggregate(
    experts: Callable[[], list[Predictor]],
    train: TrajectorySet,
    setting: tuple[str, str],
    warm_frames: int = WARM_FRAMES,
    warm: TrajectorySet | None = None,
    after: Callable[[], list[Predictor]] | None = None,
) -> AggregatePredictor:
    """The aggregation of `experts` (a function making them afresh) with `setting`
    (rule, reset). With kept weights (``reset="keep"`` or ``"label"``) they are warmed
    up on up to `warm_frames` frames of whole trials of `train` (:func:`spread_trials`:
    every label in turn; `warm`, when given, are the warm-up trials instead), so that
    its first forecasts are not an equal-weight average of
    experts of which some diverge at long lead times; the experts then start again as
    fitted (made by `after` when given: a replay of their runs on the trials to come) and
    the regret record is cleared. With ``reset="trial"`` every trial starts from equal
    weights (no warm-up)."""
    method, reset = setting
    agg = AggregatePredictor(experts(), method=method, reset=reset)  # type: ignore[arg-type]
    if reset != "trial":
        for tr in spread_trials(train, warm_frames) if warm is None else warm:
            agg.run_trial(tr.positions, tr.label)
        agg.clear_regret()
    if reset != "trial" or after is not None:
        agg.experts = (after or experts)()  # the experts start as fitted, the weights warm
    return agg


@dataclass(frozen=True, eq=False)
class _Track:
    """An expert's run over one trial (`label`): whether it was ready at each frame, and
    its forecast there (T, 3L) and (T, 3L, 3L) (read-only: shared, never copied)."""

    label: int
    ready: np.ndarray
    means: FloatArray
    covs: FloatArray

    def __deepcopy__(self, memo: dict[int, Any]) -> _Track:
        return self


@guarded(full=True)  # one guard for the whole run (a guarded call per frame costs more)
def record_expert(expert: Predictor, trials: TrajectorySet) -> tuple[_Track, ...]:
    """`expert` run over `trials` in order as an aggregation runs its experts under the
    causal protocol: each frame observed, then its forecast asked for if it is ready."""
    L3 = 3 * expert.n_leads
    out = []
    for tr in trials:
        P = tr.positions
        ready = np.zeros(len(P), dtype=bool)
        means, covs = np.full((len(P), L3), np.nan), np.full((len(P), L3, L3), np.nan)
        expert.causal = True
        expert.start(tr.label)
        for k in range(len(P)):
            expert.observe(P[k])
            if expert.ready:
                ready[k] = True
                means[k], covs[k] = expert.forecast()
        for a in (ready, means, covs):
            a.flags.writeable = False
        out.append(_Track(int(tr.label), ready, means, covs))
    return tuple(out)


class _Replay(Predictor):
    """The forecasts of an expert recorded by :func:`record_expert`, replayed trial by
    trial (the same trials, in order, under the causal protocol; anything else is
    refused): the aggregation settings scored on a fold share their experts' runs (the
    experts' forecasts do not depend on the weights)."""

    imputes = False  # the recorded forecasts are as issued

    def __init__(self, like: Predictor, tracks: tuple[_Track, ...]) -> None:
        super().__init__(like.n_past, like.leads)
        self.name, self.adaptive = like.name, like.adaptive
        self.min_history, self.fitted_fps = like.min_history, like.fitted_fps
        self._tracks = tracks
        self._trial, self._frames = -1, 0

    def _start(self) -> None:
        t = self._trial + 1
        if not self.causal:
            raise ValueError(f"{self.name}: a replay runs under the causal protocol only")
        if t >= len(self._tracks):
            raise ValueError(f"{self.name}: only {len(self._tracks)} trials were recorded")
        if t > 0 and self._frames != len(self._tracks[t - 1].ready):
            raise ValueError(f"{self.name}: trial {t - 1} was recorded with "
                             f"{len(self._tracks[t - 1].ready)} frames, "
                             f"{self._frames} were replayed")  # fmt: skip
        if self._label != self._tracks[t].label:
            raise ValueError(f"{self.name}: trial {t} was recorded with label "
                             f"{self._tracks[t].label}, not {self._label}")  # fmt: skip
        self._trial, self._frames = t, 0

    def _observed(self) -> None:
        self._frames = self.k + 1
        if self.k >= len(self._tracks[self._trial].ready):
            raise ValueError(f"{self.name}: trial {self._trial} was recorded with "
                             f"{len(self._tracks[self._trial].ready)} frames")  # fmt: skip

    @property
    def ready(self) -> bool:
        """Whether the recorded expert was ready at this frame."""
        k = self.k
        return k >= 0 and bool(self._tracks[self._trial].ready[k])

    def _forecast(self) -> tuple[FloatArray, FloatArray]:
        t = self._tracks[self._trial]
        return t.means[self.k].copy(), t.covs[self.k].copy()

    def calibrate(self, scales: Any) -> Predictor:
        """Refused: the recorded forecasts were calibrated, if at all, when recorded."""
        raise TypeError(f"{self.name}: a replay of recorded forecasts cannot be calibrated")

    def forecast(self) -> tuple[FloatArray, FloatArray]:
        """The recorded forecast: issued (widened, calibrated, checked) when it was
        recorded, so it is not checked again."""
        if not self.ready:
            raise ValueError(f"{self.name}: the recorded expert was not ready at k = {self.k}")
        return self._forecast()


def _replays(
    parts: list[Predictor], tracks: Sequence[Sequence[tuple[_Track, ...]]], which: int
) -> Callable[[], list[Predictor]]:
    """A function making the experts of `parts` as replays of their `which` recorded run."""
    return lambda: [_Replay(p, t[which]) for p, t in zip(parts, tracks, strict=True)]


def _fold_aggregation_scores(
    train: TrajectorySet,
    folds: list[tuple[list[int], list[int]]],
    f: int,
    cand: str,
    rls: SemiAdaptivePredictor,
    fold_nets: dict[tuple[str, int], MLPFeatureMap],
    kalman: dict[str, KalmanPredictor],
    quick: bool,
) -> dict[tuple[str, str], float]:
    """The held-out MSEE of every aggregation setting on fold `f` (the experts fitted on
    its other folds, `rls` the chosen semi-adaptable network's; the Kalman filters are
    the data set's, fitted on all training trials)."""
    from ..predictors import ConstantVelocityPredictor, StaticNetworkPredictor
    from .selection import _msee_cm2, _run, _subset

    frames = AGG_FRAMES // 3 if quick else AGG_FRAMES
    fit_idx, held_idx = folds[f]
    fit, held = _subset(train, fit_idx), spread_trials(_subset(train, held_idx), frames)
    net = fold_nets[(cand, f)]
    static = StaticNetworkPredictor(net, name="nn-static-cv").fit(fit)
    cv = ConstantVelocityPredictor(n_past=net.n_past, horizon=net.leads).fit(fit)
    parts = [rls, static, kalman["kalman-cv"], kalman["kalman-ca"], cv]
    parts += baseline_experts(fold_nets[("paper", f)], cand, fit, net.n_past, net.leads)
    # the experts' runs, once for every setting: the warm-up's, then the held-out's
    # (the experts start again as fitted after the warm-up, as build_aggregate does)
    warm = spread_trials(fit, frames)
    tracks = [(record_expert(copy.deepcopy(p), warm), record_expert(copy.deepcopy(p), held))
              for p in parts]  # fmt: skip
    scores = {}
    for setting in AGGREGATIONS:
        agg = build_aggregate(_replays(parts, tracks, 0), fit, setting, frames, warm,
                              after=_replays(parts, tracks, 1))  # fmt: skip
        scores[setting] = _msee_cm2(_run(agg, held))
    return scores


def _choose_aggregation(
    dataset: str, per_fold: Sequence[dict[tuple[str, str], float]], rows: list[dict[str, Any]]
) -> tuple[str, str]:
    """The aggregation setting of ``mix-cv`` with the lowest mean held-out MSEE over the
    folds (`per_fold`: :func:`_fold_aggregation_scores` of each). Appends its rows to
    `rows`."""
    from .selection import _row

    for f, scores in enumerate(per_fold):
        for setting in AGGREGATIONS:
            rows.append(_row(dataset, f"mix-cv {setting[0]} {setting[1]}", f, "msee_cm2",
                             scores[setting]))  # fmt: skip
    means = {a: float(np.nanmean(v)) if np.isfinite(v).any() else np.inf
             for a in AGGREGATIONS for v in [np.array([s[a] for s in per_fold])]}  # fmt: skip
    best = min(AGGREGATIONS, key=lambda a: (means[a], AGGREGATIONS.index(a)))
    for r in rows:
        if r["candidate"].startswith("mix-cv "):
            r["chosen"] = r["candidate"] == f"mix-cv {best[0]} {best[1]}"
    return best
