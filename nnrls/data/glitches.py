r"""Physically impossible frames in raw recordings: found, trimmed or marked missing.

Real recordings have glitches: an initialisation pose with every joint at the origin
before the data start, a marker swapped for a frame, a dropped sample filled with
zeros. One such take dominates any squared-error score (``run.mat`` take 09 starts with
4 frames at the origin and then jumps 1.08 m in 1/120 s). :func:`clean_positions` finds

* frames **at the origin**: every coordinate of every joint within `origin_tol` of zero;
* frames that move **faster than** `max_speed` from the frame before them (metres per
  second; default 25 m/s, above the fastest motion of the CMU takes, a sprinting foot
  at 15 m/s, and far below a glitch's jump, 130 m/s in ``run.mat`` take 09): the
  trajectory is cut at every such jump, and a piece shorter than `min_run` frames
  between jumps is a glitch (a long piece on both sides of a jump is real motion kept
  as it is);

then trims leading and trailing bad frames and turns interior ones into missing frames
(NaN rows, which every predictor handles: :class:`~nnrls.predictors.Predictor`), with
one :class:`DataGlitchWarning` per trial that names the trial and the frames.

The raw readers apply it (the ``cmu`` set from ``run.mat`` and ASF/AMC, and users'
files); the authors' processed files (``cmu-paper``, Kinect) are kept exactly as stored,
because the reproduction needs them window by window, and the evaluation only marks
their impossible frames missing (:func:`mark_glitches`: no frame is removed, so every
other window stays where it was).

Examples
--------
>>> p = np.column_stack([np.linspace(0, 1, 50), np.ones(50), np.ones(50)])
>>> p[:3] = 0.0  # an initialisation pose
>>> with warnings.catch_warnings():
...     warnings.simplefilter("ignore")
...     out, report = clean_positions(p, 120.0, "demo")
>>> out.shape, report.trimmed_start, report.missing
((47, 3), 3, ())
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import FloatArray

__all__ = [
    "MAX_SPEED",
    "DataGlitchWarning",
    "GlitchReport",
    "UnitHintWarning",
    "bad_frames",
    "clean_positions",
    "mark_glitches",
]

#: Default speed limit of a joint, m/s.
MAX_SPEED = 25.0


class DataGlitchWarning(UserWarning):
    """Frames of a raw recording were trimmed or marked missing as impossible."""


class UnitHintWarning(DataGlitchWarning):
    """A :class:`DataGlitchWarning` whose recording reaches beyond 50 m: very likely not in
    metres (the command line refuses it unless ``--unit`` is given)."""


@dataclass(frozen=True)
class GlitchReport:
    """What :func:`clean_positions` removed from one trial."""

    trial_id: str
    frames: int  #: frames before cleaning
    trimmed_start: int  #: leading frames removed
    trimmed_end: int  #: trailing frames removed
    missing: tuple[int, ...]  #: interior frames (indices before trimming) now NaN

    @property
    def changed(self) -> bool:
        """Whether anything was removed."""
        return bool(self.trimmed_start or self.trimmed_end or self.missing)

    def describe(self) -> str:
        """One line for a warning or a log."""
        parts = []
        if self.trimmed_start:
            n = self.trimmed_start
            parts.append("the first frame trimmed" if n == 1 else f"the first {n} frames trimmed")
        if self.trimmed_end:
            n = self.trimmed_end
            parts.append("the last frame trimmed" if n == 1 else f"the last {n} frames trimmed")
        if self.missing:
            shown = ", ".join(str(i) for i in self.missing[:10])
            more = f" and {len(self.missing) - 10} more" if len(self.missing) > 10 else ""
            parts.append(f"frames {shown}{more} marked missing")
        return f"{self.trial_id}: " + "; ".join(parts)


def bad_frames(
    positions: FloatArray,
    fps: float | None,
    *,
    max_speed: float = MAX_SPEED,
    origin_tol: float = 1e-9,
    min_run: int = 5,
) -> NDArray[np.bool_]:
    """Which frames are impossible (see the module); positions (T, 3) or (T, J, 3).

    Frames that are already missing (NaN) are not bad; a jump is measured from the last
    observed frame, with the limit growing with the frames in between. Without a frame
    rate (`fps` None) only the frames at the origin are found.
    """
    P = np.asarray(positions, dtype=float)
    P = P.reshape(P.shape[0], -1)
    observed = np.isfinite(P).all(axis=1)
    bad: NDArray[np.bool_] = observed & (
        np.abs(np.where(np.isfinite(P), P, 0.0)).max(axis=1) <= origin_tol
    )
    idx = np.flatnonzero(observed & ~bad)
    if idx.size < 2 or fps is None:
        return bad
    # the largest joint displacement between consecutive good frames, per frame gap
    Q = P[idx].reshape(idx.size, -1, 3)
    step = np.linalg.norm(np.diff(Q, axis=0), axis=2).max(axis=1)
    jump = step > max_speed / fps * np.diff(idx)
    # pieces between jumps; short pieces are glitches
    cuts = np.flatnonzero(jump) + 1
    pieces = np.split(np.arange(idx.size), cuts)
    if len(pieces) > 1:
        longest = max(len(p) for p in pieces)
        for p in pieces:
            if len(p) < min(min_run, longest):
                bad[idx[p]] = True
    return bad


def unit_hint(positions: FloatArray) -> str:
    """A hint at the unit when positions reach beyond 50 m from the origin (no room a
    recording is made in is that large: the file is likely in centimetres or
    millimetres), else ''.

    >>> unit_hint(np.array([[1200.0, 300.0, 900.0]]))  # doctest: +ELLIPSIS
    'the positions reach 1200 m from the origin: ... --unit 0.001 ...'
    """
    P = np.asarray(positions, dtype=float)
    far = float(np.max(np.abs(P), initial=0.0, where=np.isfinite(P)))
    if far <= 50.0:
        return ""
    return (
        f"the positions reach {far:.4g} m from the origin: if the file is in millimetres "
        "or centimetres, give --unit 0.001 or --unit 0.01 (metres per unit; unit= of "
        "read_recordings and read_bvh)"
    )


def _then(hint: str) -> str:
    return f"; {hint}" if hint else ""


def clean_positions(
    positions: FloatArray,
    fps: float,
    trial_id: str,
    *,
    max_speed: float = MAX_SPEED,
    origin_tol: float = 1e-9,
    min_run: int = 5,
) -> tuple[FloatArray, GlitchReport]:
    """Trim leading and trailing impossible frames, mark interior ones missing (NaN).

    Returns the cleaned positions (a new array; fewer frames when trimmed) and a
    :class:`GlitchReport`; warns with :class:`DataGlitchWarning` when anything changed.
    """
    P = np.array(positions, dtype=float)
    bad = bad_frames(P, fps, max_speed=max_speed, origin_tol=origin_tol, min_run=min_run)
    T = P.shape[0]
    keep = np.flatnonzero(~bad & np.isfinite(P.reshape(T, -1)).all(axis=1))
    if keep.size == 0:
        report = GlitchReport(trial_id, T, T, 0, ())
        warnings.warn(
            f"{trial_id}: every frame is impossible or missing; the trial is empty"
            f"{_then(unit_hint(P))}",
            UnitHintWarning if unit_hint(P) else DataGlitchWarning,
            stacklevel=2,
        )
        return P[:0], report
    first, last = int(keep[0]), int(keep[-1])
    interior = np.flatnonzero(bad[first : last + 1]) + first
    P[interior] = np.nan
    report = GlitchReport(trial_id, T, first, T - 1 - last, tuple(int(i) for i in interior))
    if not report.changed and unit_hint(P):
        warnings.warn(f"{trial_id}: {unit_hint(P)}", UnitHintWarning, stacklevel=2)
    if report.changed:
        warnings.warn(
            f"impossible frames removed from {report.describe()} (a joint at the origin "
            f"or faster than {max_speed:g} m/s){_then(unit_hint(P))}",
            UnitHintWarning if unit_hint(P) else DataGlitchWarning,
            stacklevel=2,
        )
    return P[first : last + 1], report


def mark_glitches(ts: Any, *, max_speed: float = MAX_SPEED) -> Any:
    """A copy of a trajectory set with its impossible frames marked missing (NaN).

    Nothing is trimmed (the frames keep their indices); one :class:`DataGlitchWarning`
    per trial with glitches names the trial and the frames.
    """
    from .trajectory import TrajectorySet

    out = []
    for tr in ts:
        bad = bad_frames(tr.positions, tr.fps, max_speed=max_speed)
        if bad.any():
            P = np.array(tr.positions, dtype=float)
            P[bad] = np.nan
            frames = np.flatnonzero(bad).tolist()
            shown = ", ".join(str(i) for i in frames[:10]) + (" ..." if len(frames) > 10 else "")
            warnings.warn(
                f"{tr.trial_id}: frames {shown} are impossible (a joint at the origin or "
                f"faster than {max_speed:g} m/s) and are marked missing{_then(unit_hint(P))}",
                DataGlitchWarning,
                stacklevel=2,
            )
            tr = replace(tr, positions=P, meta={**tr.meta, "glitches": f"frames {shown} missing"})
        out.append(tr)
    far = next((t for t in ts if unit_hint(t.positions)), None)
    if far is not None:  # once for the set
        warnings.warn(
            f"{far.trial_id}: {unit_hint(far.positions)}", DataGlitchWarning, stacklevel=2
        )
    return TrajectorySet(out, ts.name)
