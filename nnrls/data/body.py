"""The whole body: CMU takes with all 31 joints (the ``cmu-body`` data set).

The same takes as the ``cmu`` set (:mod:`nnrls.data.cmu`): the subject 02 walk, run and
jump takes by forward kinematics of the ASF/AMC files, cut into segments of about 1.5 s,
and the 14 running takes of ``run.mat``, all 31 joints in the ASF's order (the root, then
the bones in file order), in metres, with impossible frames removed
(:mod:`nnrls.data.glitches`). A :class:`BodyTrial` holds one take's (T, J, 3)
positions; a :class:`BodySet` splits by trial exactly as the one-joint sets do.

Examples
--------
>>> t = BodyTrial(np.zeros((5, 2, 3)) + 1.0, 1, "a", ("root", "head"), fps=120.0)
>>> t.n_joints, len(t), t.joint("head").shape
(2, 5, (5, 3))
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import FloatArray, check_magnitude, reject_non_real
from .asfamc import forward_kinematics, read_amc, read_asf
from .authors import CMU_LABELS, CMU_UNIT
from .cmu import RUN_FILE, SUBJECT02, TAKES, _segments, read_run_mat
from .directory import find_file
from .glitches import clean_positions
from .readers import check_fps
from .trajectory import Trajectory, TrajectorySet, as_label, check_trial_id, check_trial_set

__all__ = ["JOINT_GROUPS", "BodySet", "BodyTrial", "check_body_set", "load_cmu_body",
           "skeleton_bones"]  # fmt: skip

#: The joint groups of the whole-body scores (ASF joint names).
JOINT_GROUPS: dict[str, tuple[str, ...]] = {
    "arms": ("lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb",
             "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb"),
    "legs": ("lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes",
             "rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes"),
    "torso": ("root", "lowerback", "upperback", "thorax"),
    "head": ("lowerneck", "upperneck", "head"),
}  # fmt: skip


@dataclass(frozen=True, eq=False)
class BodyTrial:
    """All joints of one trial: positions (T, J, 3) in metres (NaN: missing)."""

    positions: FloatArray
    label: int
    trial_id: str
    joints: tuple[str, ...]
    fps: float = 120.0
    label_name: str = ""
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        given: Any = self.joints
        if isinstance(given, str) or not isinstance(given, Sequence):
            raise TypeError(f"joints must be a sequence of joint names, got {given!r}")
        joints = tuple(given)
        if not all(isinstance(j, str) and j for j in joints) or len(set(joints)) != len(joints):
            raise ValueError(f"joints must be distinct non-empty names, got {joints[:8]}")
        reject_non_real("positions", self.positions)
        try:
            P = np.array(self.positions, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TypeError("positions must be a numeric array of shape (T, J, 3)") from exc
        if P.ndim != 3 or P.shape[2] != 3 or P.shape[1] != len(joints):
            raise ValueError(f"positions must have shape (T, {len(joints)}, 3), got {P.shape}")
        if np.isinf(P).any():
            raise ValueError("positions must not be infinite (a missing frame is NaN)")
        check_magnitude("positions", P, allow_nan=True)
        P.setflags(write=False)
        object.__setattr__(self, "positions", P)
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "label", as_label(self.label))
        check_trial_id(self.trial_id)
        object.__setattr__(self, "fps", check_fps(self.fps))

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    def joint(self, name: str) -> FloatArray:
        """One joint's positions (T, 3)."""
        out: FloatArray = self.positions[:, self.joints.index(name)]
        return out


class BodySet(Sequence[BodyTrial]):
    """Whole-body trials (a data set or one split of it)."""

    def __init__(self, trials: Sequence[BodyTrial], name: str = "cmu-body") -> None:
        given: Any = trials
        if isinstance(given, str | bytes | np.ndarray) or not isinstance(given, Iterable):
            raise TypeError(f"trials must be a sequence of BodyTrial, got {type(given).__name__}")
        self._items: tuple[BodyTrial, ...] = tuple(given)
        bad = next((t for t in self._items if not isinstance(t, BodyTrial)), None)
        if bad is not None:
            raise TypeError(
                f"a BodySet holds BodyTrial objects, got a {type(bad).__name__}: wrap arrays "
                "as BodyTrial(positions (T, J, 3), label, trial_id, joints)"
            )
        ids = [t.trial_id for t in self._items]
        repeated = sorted(i for i, n in Counter(ids).items() if n > 1)
        if repeated:
            raise ValueError(f"trial ids must be unique, repeated: {repeated[:5]}")
        self.name = name
        joints = {t.joints for t in self._items}
        if len(joints) > 1:
            raise ValueError("every trial of a BodySet must have the same joints")
        self.joints: tuple[str, ...] = next(iter(joints)) if joints else ()

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i: int) -> BodyTrial:  # type: ignore[override]
        return self._items[i]

    def __iter__(self) -> Iterator[BodyTrial]:
        return iter(self._items)

    @property
    def n_frames(self) -> int:
        return sum(len(t) for t in self._items)

    def joint_set(self, name: str) -> TrajectorySet:
        """One joint of every trial as a one-joint :class:`TrajectorySet`."""
        return TrajectorySet(
            [Trajectory(t.joint(name), t.label, t.trial_id, fps=t.fps,
                        label_name=t.label_name, joint=name, meta=dict(t.meta))
             for t in self._items],
            f"{self.name}:{name}",
        )  # fmt: skip

    def split(self, fraction: float = 0.8, *, seed: int = 0) -> tuple[BodySet, BodySet]:
        """Split by trial as :meth:`TrajectorySet.split` does (stratified, seeded)."""
        proxy = self.joint_set(self.joints[0])
        a, b = proxy.split(fraction, seed=seed)
        by = {t.trial_id: t for t in self._items}
        return (
            BodySet([by[t.trial_id] for t in a], self.name),
            BodySet([by[t.trial_id] for t in b], self.name),
        )


def skeleton_bones() -> list[tuple[str, str]]:
    """(parent, child) joint pairs of the CMU skeleton, for drawing."""
    sk = read_asf(find_file(f"{SUBJECT02}/02.asf"))
    return [(sk.bones[b].parent or "root", b) for b in sk.order[1:]]


def load_cmu_body(segment_seconds: float | None = 1.5) -> BodySet:
    """The whole-body CMU set (see the module)."""
    sk = read_asf(find_file(f"{SUBJECT02}/02.asf"))
    names = tuple(sk.order)
    trials = []
    for take, label in TAKES.items():
        raw = forward_kinematics(sk, read_amc(find_file(f"{SUBJECT02}/{take}.amc")))
        joints, _ = clean_positions(raw, 120.0, f"cmu-body-02-{take}")
        for i, sl in enumerate(_segments(joints.shape[0], 120.0, segment_seconds)):
            trials.append(
                BodyTrial(joints[sl], label, f"cmu-body-02-{take}-{i}", names, 120.0,
                          CMU_LABELS[label], f"{SUBJECT02}/{take}.amc",
                          {"group": f"02_{take}"})
            )  # fmt: skip
    for i, raw in enumerate(read_run_mat()):
        joints, _ = clean_positions(raw * CMU_UNIT, 120.0, f"cmu-body-runmat-{i:02d}")
        trials.append(
            BodyTrial(
                joints,
                2,
                f"cmu-body-runmat-{i:02d}",
                names,
                120.0,
                "run",
                RUN_FILE,
                {"group": f"runmat-{i:02d}"},
            )
        )
    return BodySet(trials, "cmu-body")


def check_body_set(name: str, value: Any) -> None:
    """Raise unless `value` is a non-empty :class:`BodySet` (or a sequence of
    :class:`BodyTrial`), naming the argument `name`."""
    check_trial_set(name, value, BodyTrial, "BodySet of whole-body trials (nnrls.data: "
                    "load_cmu_body, BodySet([BodyTrial(...), ...]))",
                    "BodyTrial(positions (T, J, 3), label, trial_id, joints)")  # fmt: skip
    if len({t.joints for t in value}) > 1:
        raise ValueError(f"every trial of {name} must have the same joints")
