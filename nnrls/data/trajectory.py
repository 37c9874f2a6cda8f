"""Trajectories of one joint and sets of them, with splits by trial."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from .._validation import FloatArray, as_positions, check_range, reject_non_real

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["Trajectory", "TrajectorySet", "as_label", "check_trajectory_set", "check_trial_id",
           "check_trial_set"]  # fmt: skip


def as_label(label: Any) -> int:
    """An action label as an int (a bool, a float or a string is refused: names are mapped
    to integers by the readers, which keep the name in ``label_name``)."""
    if isinstance(label, bool) or not isinstance(label, (int, np.integer)):
        hint = (
            "; string labels are mapped to integers by the readers "
            "(nnrls.data.read_csv, from_pandas), which keep the name in label_name"
            if isinstance(label, str)
            else ""
        )
        raise TypeError(
            f"label must be an integer action label, got {label!r} ({type(label).__name__}){hint}"
        )
    return int(label)


def check_trial_id(trial_id: Any) -> None:
    """Refuse a trial id that is not a non-empty string."""
    if not isinstance(trial_id, str) or not trial_id:
        raise TypeError(f"trial_id must be a non-empty string, got {trial_id!r}")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Positions of one joint in one trial.

    Parameters
    ----------
    positions : array_like, shape (T, 3)
        Positions in metres. A row with NaN is a missing frame (tracking loss); infinite
        values are rejected.
    label : int
        Action label a (as the network sees it). Readers of files with string labels map
        them to integers and keep the name in `label_name`.
    trial_id : str
        Unique name of the trial within its data set.
    fps : float, optional
        Frame rate; used for the time axis when `timestamps` is None.
    timestamps : array_like, shape (T,), optional
        Seconds since the first frame: finite and strictly increasing.
    label_name : str
        Human-readable action name.
    subject, joint, source : str
        Who, which joint, and where the data came from.
    smoothed : bool
        Whether the positions have already been through the paper's smoothing filter
        :math:`p_s(k) = 0.6 p(k-1) + 0.4 p(k)` (the authors' processed files have).

    Examples
    --------
    >>> tr = Trajectory(np.zeros((4, 3)), label=1, trial_id="a", fps=2.0)
    >>> tr.times
    array([0. , 0.5, 1. , 1.5])
    """

    positions: FloatArray
    label: int
    trial_id: str
    fps: float | None = None
    timestamps: FloatArray | None = None
    label_name: str = ""
    subject: str = ""
    joint: str = ""
    source: str = ""
    smoothed: bool = False
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pos = as_positions("positions", self.positions)  # NaN rows: missing frames
        pos.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "label", as_label(self.label))
        check_trial_id(self.trial_id)
        if self.timestamps is not None:
            reject_non_real("timestamps", self.timestamps)
            ts = np.array(self.timestamps, dtype=float)
            if ts.shape != (pos.shape[0],):
                raise ValueError(f"timestamps must have shape ({pos.shape[0]},), got {ts.shape}")
            if not np.isfinite(ts).all():
                raise ValueError("timestamps must be finite")
            if ts.size > 1 and not np.all(np.diff(ts) > 0):
                bad = int(np.flatnonzero(np.diff(ts) <= 0)[0]) + 1
                raise ValueError(
                    f"timestamps must be strictly increasing (frame {bad}: {ts[bad]!r} after "
                    f"{ts[bad - 1]!r})"
                )
            ts.setflags(write=False)
            object.__setattr__(self, "timestamps", ts)
        if self.fps is not None:
            object.__setattr__(
                self, "fps", check_range("fps", self.fps, 0, np.inf, low_open=True, high_open=True)
            )

    @property
    def missing(self) -> np.ndarray:
        """Boolean mask (T,) of the missing frames (NaN rows)."""
        out: np.ndarray = np.isnan(self.positions[:, 0])
        return out

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def first_frame(self) -> int:
        """The number of the first frame in the file it was read from (``meta["first_frame"]``:
        a CSV's frame number, else the 0-based index in the file, after leading frames that
        cleaning trimmed); 0 when unknown."""
        return int(self.meta.get("first_frame", 0))

    @property
    def start_time(self) -> float:
        """The file's time of the first frame, seconds (``meta["t0"]``: a CSV's t column),
        else :attr:`first_frame` / fps."""
        if "t0" in self.meta:
            return float(self.meta["t0"])
        return self.first_frame / self.fps if self.fps else float(self.first_frame)

    def meta_from(self, n: int) -> dict[str, Any]:
        """`meta` for this trial's frames from frame n on (its first frame and start time
        moved n frames later), for a trimmed copy or a segment."""
        meta = {**self.meta, "first_frame": self.first_frame + n}
        if "t0" in self.meta:
            meta["t0"] = self.start_time + n / (self.fps or 1.0)
        return meta

    @property
    def times(self) -> FloatArray:
        """Seconds since the first frame (timestamps, or frame index / fps)."""
        if self.timestamps is not None:
            return self.timestamps
        if self.fps is None:
            return np.arange(len(self), dtype=float)
        return np.arange(len(self)) / self.fps

    def __repr__(self) -> str:
        return (
            f"Trajectory(trial_id={self.trial_id!r}, label={self.label} "
            f"({self.label_name}), frames={len(self)}, source={self.source!r})"
        )


class TrajectorySet(Sequence[Trajectory]):
    """An ordered collection of trajectories (a data set or one split of it).

    Examples
    --------
    >>> a = Trajectory(np.zeros((5, 3)), 1, "a")
    >>> b = Trajectory(np.ones((6, 3)), 2, "b")
    >>> ts = TrajectorySet([a, b], name="toy")
    >>> len(ts), ts.n_frames, ts.label_counts()
    (2, 11, {1: 1, 2: 1})
    """

    def __init__(self, trajectories: Iterable[Trajectory], name: str = "") -> None:
        self._items: tuple[Trajectory, ...] = tuple(trajectories)
        for tr in self._items:
            if not isinstance(tr, Trajectory):
                raise TypeError(f"TrajectorySet holds Trajectory objects, got {type(tr).__name__}")
        ids = [tr.trial_id for tr in self._items]
        if len(set(ids)) != len(ids):
            dup = [k for k, v in Counter(ids).items() if v > 1]
            raise ValueError(f"trial ids must be unique, repeated: {dup[:5]}")
        self.name = name

    def __len__(self) -> int:
        return len(self._items)

    @overload
    def __getitem__(self, index: int) -> Trajectory: ...

    @overload
    def __getitem__(self, index: slice) -> TrajectorySet: ...

    def __getitem__(self, index: int | slice) -> Trajectory | TrajectorySet:
        if isinstance(index, slice):
            return TrajectorySet(self._items[index], self.name)
        return self._items[index]

    def __iter__(self) -> Iterator[Trajectory]:
        return iter(self._items)

    def __add__(self, other: TrajectorySet) -> TrajectorySet:
        if not isinstance(other, TrajectorySet):
            return NotImplemented
        name = self.name if self.name == other.name else f"{self.name}+{other.name}"
        return TrajectorySet(self._items + other._items, name)

    def __repr__(self) -> str:
        return (
            f"TrajectorySet(name={self.name!r}, trials={len(self)}, frames={self.n_frames}, "
            f"labels={self.label_counts()})"
        )

    @property
    def n_frames(self) -> int:
        """Total number of frames."""
        return sum(len(tr) for tr in self._items)

    def label_counts(self) -> dict[int, int]:
        """Number of trials per label, in label order."""
        return dict(sorted(Counter(tr.label for tr in self._items).items()))

    def select(self, labels: Iterable[int]) -> TrajectorySet:
        """The trajectories whose label is in `labels`."""
        keep = set(labels)
        return TrajectorySet([tr for tr in self._items if tr.label in keep], self.name)

    @property
    def label_names(self) -> dict[int, str]:
        """Action label -> name, for the labels that have one."""
        names = {tr.label: tr.label_name for tr in self._items if tr.label_name}
        return dict(sorted(names.items()))

    def to_pandas(self) -> pd.DataFrame:
        """The long format of :mod:`nnrls.data.readers`: one row per frame, the columns
        ``trial, frame, t, x, y, z, label, label_name`` (metres, seconds).

        :func:`nnrls.data.from_pandas` reads it back into the same set.
        """
        import pandas as pd

        cols = ["trial", "frame", "t", "x", "y", "z", "label", "label_name"]
        frames = [
            pd.DataFrame(
                {
                    "trial": [tr.trial_id] * len(tr),
                    "frame": tr.first_frame + np.arange(len(tr)),
                    "t": tr.times,
                    "x": tr.positions[:, 0],
                    "y": tr.positions[:, 1],
                    "z": tr.positions[:, 2],
                    "label": np.full(len(tr), tr.label),
                    "label_name": [tr.label_name] * len(tr),
                }
            )
            for tr in self._items
        ]
        if not frames:
            return pd.DataFrame(columns=cols)
        return pd.concat(frames, ignore_index=True)

    def split(
        self,
        fraction: float = 0.8,
        *,
        seed: int | np.random.Generator = 0,
        stratify: bool = True,
        by_group: bool = False,
    ) -> tuple[TrajectorySet, TrajectorySet]:
        """Split by trial into (train, test), seeded; never splits a trial, nor a group.

        With `by_group` (as ``nnrls evaluate --data`` splits your trials), when trials
        name their group (``meta["group"]``: a person, a style, a take; the segments of
        one recording share their take's) and there are two groups or more, whole groups
        are split: ``round(fraction * G)`` of the G groups go to train, at
        least one on each side, so the test measures a person or take never seen.
        Otherwise, with `stratify`, each label's trials are split separately:
        ``round(fraction * n)`` go to train, but at least one trial stays on each side
        when a label has two or more (a label with one trial goes to train). Order within
        each part is kept.

        Examples
        --------
        >>> ts = TrajectorySet([Trajectory(np.zeros((3, 3)), i % 2, str(i)) for i in range(10)])
        >>> train, test = ts.split(0.8, seed=1)
        >>> len(train), len(test), test.label_counts()
        (8, 2, {0: 1, 1: 1})
        >>> people = TrajectorySet([Trajectory(np.zeros((3, 3)), 1, str(i),
        ...                                    meta={"group": f"p{i % 5}"}) for i in range(10)])
        >>> train, test = people.split(0.8, seed=1, by_group=True)
        >>> sorted({t.meta["group"] for t in test}), len(train)
        (['p3'], 8)
        """
        frac = check_range("fraction", fraction, 0.0, 1.0)
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        named = [str(tr.meta.get("group") or "") for tr in self._items]
        units = sorted(set(named))
        if by_group and all(named) and len(units) >= 2:
            k = round(frac * len(units))
            if 0.0 < frac < 1.0:
                k = min(max(k, 1), len(units) - 1)
            keep = {units[int(i)] for i in rng.permutation(len(units))[:k]}
            train = [tr for tr, g in zip(self._items, named, strict=True) if g in keep]
            test = [tr for tr, g in zip(self._items, named, strict=True) if g not in keep]
            return TrajectorySet(train, self.name), TrajectorySet(test, self.name)
        groups: dict[int, list[int]] = {}
        for i, tr in enumerate(self._items):
            groups.setdefault(tr.label if stratify else 0, []).append(i)
        train_idx: set[int] = set()
        for key in sorted(groups):
            idx = np.array(groups[key])
            n = len(idx)
            k = round(frac * n)
            if n >= 2 and 0.0 < frac < 1.0:
                k = min(max(k, 1), n - 1)
            chosen = rng.permutation(idx)[:k]
            train_idx.update(int(i) for i in chosen)
        train = [tr for i, tr in enumerate(self._items) if i in train_idx]
        test = [tr for i, tr in enumerate(self._items) if i not in train_idx]
        return TrajectorySet(train, self.name), TrajectorySet(test, self.name)


def check_trajectory_set(name: str, value: Any) -> None:
    """Raise unless `value` is a non-empty :class:`TrajectorySet` (or a sequence of
    :class:`Trajectory`), naming the argument `name`.

    Examples
    --------
    >>> check_trajectory_set("train", [Trajectory(np.zeros((5, 3)), 1, "a")])
    >>> check_trajectory_set("train", np.zeros((5, 3)))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    TypeError: train must be a TrajectorySet (nnrls.data: read_csv, load_dataset, ...
    """
    check_trial_set(name, value, Trajectory, "TrajectorySet (nnrls.data: read_csv, "
                    "load_dataset, or TrajectorySet([Trajectory(...), ...]))",
                    "Trajectory(positions, label, trial_id)")  # fmt: skip


def check_trial_set(name: str, value: Any, kind: type, what: str, wrap: str) -> None:
    """Raise unless `value` is a non-empty sequence of `kind` trials (`what` names the
    set, `wrap` how to make a trial), naming the argument `name`."""
    if isinstance(value, str | bytes | np.ndarray) or not isinstance(value, Sequence):
        raise TypeError(f"{name} must be a {what}, got {type(value).__name__}")
    bad = next((t for t in value if not isinstance(t, kind)), None)
    if bad is not None:
        raise TypeError(
            f"{name} must hold {kind.__name__} objects, got a {type(bad).__name__}: wrap "
            f"arrays as {wrap}"
        )
    if len(value) == 0:
        raise ValueError(f"{name} holds no trial: fitting needs at least one")
