"""Bandai-Namco-Research-Motiondataset-2: the ``bandai`` and ``bandai-body`` data sets.

A studio motion-capture corpus (Kobayashi et al., "Motion Capture Dataset for Practical
Use of AI-based Motion Editing and Stylization", arXiv 2306.08861; **licence CC BY-NC
4.0**: attribution, non-commercial use). BVH files at 30 fps, 22 joints from
``joint_Root`` (plus five end sites, which are not joints and are left out), centimetres,
Y up. Each take is one trial: its label is the *content* (walk, run, wave-right-hand, ...,
1-based in the order of ``cfg/content_label.txt``) and its *group* (the unit of
generalization, ``meta["group"]``) the *style* (active, feminine, masculine, normal,
youthful, ...).

``bandai`` is the right wrist (``Hand_R``), ``bandai-body`` all 22 joints. Both are split
by style (:func:`split_by_style`): one style is held out for test and the others train,
so the test measures a new way of moving, not new frames of a known one. The folder that
is read is whatever of the upstream folder a user has (``data/dataset-2_*.bvh``): the
subset the project's registry lists is checked by SHA-256, further upstream takes and
styles are read as they are.

Examples
--------
>>> split_styles(["active", "normal", "youthful"], seed=1)
('normal', ('active', 'youthful'))
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .body import BodySet, BodyTrial
from .directory import (
    DataNotFoundError,
    cache_dir,
    code_hash,
    data_roots,
    find_file,
    registry,
)
from .readers import read_bvh_joints
from .recordings import sha256
from .trajectory import Trajectory, TrajectorySet

__all__ = [
    "BANDAI",
    "BANDAI_GROUPS",
    "BANDAI_LICENCE",
    "BANDAI_WRIST",
    "bandai_files",
    "load_bandai",
    "load_bandai_body",
    "split_by_style",
    "split_styles",
]

#: The folder under a data root.
BANDAI = "bandai-namco-2"
#: The joint of the ``bandai`` set.
BANDAI_WRIST = "Hand_R"
#: What a download prints first.
BANDAI_LICENCE = (
    "Bandai-Namco-Research-Motiondataset-2 (c) 2022 Bandai Namco Research Inc., licensed "
    "CC BY-NC 4.0 (https://creativecommons.org/licenses/by-nc/4.0/): attribution required, "
    "non-commercial use only. Cite Kobayashi et al., arXiv 2306.08861."
)
#: The joint groups of the whole-body scores (the BVH's joint names).
BANDAI_GROUPS: dict[str, tuple[str, ...]] = {
    "arms": ("Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
             "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R"),
    "legs": ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
             "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"),
    "torso": ("joint_Root", "Hips", "Spine", "Chest"),
    "head": ("Neck", "Head"),
}  # fmt: skip
_NAME = re.compile(r"dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<take>\d+)\.bvh$")
FPS = 30.0


def _labels(root: Path, kind: str) -> list[str]:
    rel = f"{BANDAI}/cfg/{kind}_label.txt"
    path = find_file(rel) if rel in registry() else root / "cfg" / f"{kind}_label.txt"
    return [ln.strip().removeprefix("dataset-2_") for ln in path.read_text().splitlines()
            if ln.strip()]  # fmt: skip


def _root() -> Path:
    for r in data_roots():
        if (r / BANDAI / "data").is_dir():
            return r / BANDAI
    searched = ", ".join(str(r) for r in data_roots())
    raise DataNotFoundError(
        f"data folder {BANDAI}/data not found (searched {searched}); run "
        "`nnrls data download bandai` (it prints the licence first: CC BY-NC 4.0)"
    )


def bandai_files() -> list[tuple[Path, str, str, str]]:
    """Every take found: ``(path, content, style, take)``, sorted by file name.

    Registered files are checked by SHA-256 (:func:`~nnrls.data.directory.find_file`);
    other ``dataset-2_*.bvh`` files of the upstream folder are read as they are.
    """
    root = _root()
    reg = registry()
    out = []
    for p in sorted((root / "data").glob("dataset-2_*.bvh")):
        m = _NAME.match(p.name)
        if m is None:
            continue
        rel = f"{BANDAI}/data/{p.name}"
        path = find_file(rel) if rel in reg else p
        out.append((path, m["content"], m["style"], m["take"]))
    if not out:
        raise DataNotFoundError(f"no dataset-2_*.bvh file in {root / 'data'}")
    return out


#: The code that turns a take into positions: the parsed takes saved in the cache are
#: keyed by it as well as by the file's contents, so a changed reader reads again.
_READ_CODE = ("data/readers.py", "data/bvh_text.py", "data/bandai.py")


def _read(path: Path) -> tuple[np.ndarray, list[str]]:
    """The joints of one take (end sites left out), parsed once per file: later calls in
    the process take it from memory, later runs from ``cache_dir()/takes`` (a take is
    parsed in about 30 ms, the corpus in 7 s, and an evaluation reads it several times)."""
    st = path.stat()
    P, names = _read_once(str(path), st.st_size, st.st_mtime_ns)
    return P.copy(), list(names)


@functools.lru_cache(maxsize=4096)
def _read_once(path: str, size: int, mtime_ns: int) -> tuple[np.ndarray, tuple[str, ...]]:
    try:
        digest = sha256(Path(path))
    except OSError:  # unreadable: the reader says why
        digest = None
    saved = None
    if digest is not None:
        key = hashlib.sha256(f"{digest}|{code_hash(*_READ_CODE)}".encode()).hexdigest()[:32]
        saved = cache_dir() / "takes" / f"{key}.npz"
        got = _load_take(saved)
        if got is not None:
            return got
    P, names, _ = read_bvh_joints(path, unit=0.01)
    keep = [i for i, n in enumerate(names) if not n.endswith("_end")]
    P, kept = np.ascontiguousarray(P[:, keep]), tuple(names[i] for i in keep)
    if saved is not None:
        _save_take(saved, P, kept)
    P.setflags(write=False)  # held for the process: callers get copies
    return P, kept


def _load_take(saved: Path) -> tuple[np.ndarray, tuple[str, ...]] | None:
    """A take saved by :func:`_save_take`, or None (not saved, or unreadable)."""
    try:
        with np.load(saved, allow_pickle=False) as z:  # a bare array: TypeError, no `with`
            P = np.asarray(z["positions"], dtype=float)
            kept = tuple(str(n) for n in z["joints"])
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile):
        return None
    if P.ndim != 3 or P.shape[1:] != (len(kept), 3):
        return None
    P.setflags(write=False)  # held for the process: callers get copies
    return P, kept


def _save_take(saved: Path, P: np.ndarray, kept: tuple[str, ...]) -> None:
    """Write atomically (a unique temporary file, then a rename); a read-only cache only
    costs the parse next time."""
    try:
        saved.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=saved.parent, prefix=f".{saved.stem}.", suffix=".npz")
    except OSError:
        return
    tmp = Path(name)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, positions=P, joints=np.array(kept))
        tmp.replace(saved)
    except OSError:
        pass
    finally:
        tmp.unlink(missing_ok=True)


def _content_index(path: Path, content: str, contents: list[str]) -> int:
    ann = path.with_suffix(".json")
    if ann.is_file():
        return int(json.loads(ann.read_text())["content"]) + 1
    return contents.index(content) + 1


def load_bandai_body() -> BodySet:
    """All 22 joints of every take (metres), one :class:`BodyTrial` a take."""
    root = _root()
    contents = _labels(root, "content")
    trials = []
    for path, content, style, take in bandai_files():
        P, names = _read(path)
        label = _content_index(path, content, contents)
        trials.append(
            BodyTrial(P, label, f"bandai-{content}-{style}-{take}", tuple(names), FPS,
                      content, f"{BANDAI}/data/{path.name}",
                      {"group": style, "style": style})
        )  # fmt: skip
    return BodySet(trials, "bandai-body")


def load_bandai(joint: str = BANDAI_WRIST) -> TrajectorySet:
    """One joint (default the right wrist ``Hand_R``) of every take, in metres."""
    body = load_bandai_body()
    if joint not in body.joints:
        raise ValueError(f"joint must be one of {list(body.joints)}, got {joint!r}")
    return TrajectorySet(
        [Trajectory(t.joint(joint), t.label, t.trial_id,
                    fps=t.fps, label_name=t.label_name, joint=joint, source=t.source,
                    meta=dict(t.meta)) for t in body],
        "bandai",
    )  # fmt: skip


def split_styles(styles: Sequence[str], seed: int = 0) -> tuple[str, tuple[str, ...]]:
    """The held-out style and the training styles: the styles sorted, the held-out one
    chosen by the seed (seed 0: the first)."""
    names = sorted(set(styles))
    if len(names) < 2:
        raise ValueError(f"a split by style needs at least 2 styles, got {names}")
    held = names[int(seed) % len(names)]
    return held, tuple(n for n in names if n != held)


def split_by_style(
    trials: TrajectorySet, seed: int = 0, test_style: str | None = None
) -> tuple[TrajectorySet, TrajectorySet]:
    """``(train, test)``: the trials of one style (`test_style`, or chosen by
    :func:`split_styles`) are the test set, every other style trains."""
    styles = [str(tr.meta.get("group", "")) for tr in trials]
    held = split_styles(styles, seed)[0] if test_style is None else test_style
    if held not in styles:
        raise ValueError(f"test_style must be one of {sorted(set(styles))}, got {held!r}")
    train = [tr for tr, s in zip(trials, styles, strict=True) if s != held]
    test = [tr for tr, s in zip(trials, styles, strict=True) if s == held]
    return TrajectorySet(train, trials.name), TrajectorySet(test, trials.name)
