"""A user's recordings as trajectories: a CSV, BVH or ASF/AMC file, or a folder of them.

:func:`read_recordings` is what ``--data`` reads on the command line:

- a ``.csv`` file in the long format (:mod:`nnrls.data.readers`), positions in metres or
  in `unit` metres;
- a ``.bvh`` file: the joint `joint`, in `unit` metres per file unit (default 0.01: BVH
  files are usually in centimetres), at the file's own frame rate;
- an ``.amc`` file with its skeleton (the ``.asf`` beside it whose name starts the AMC's,
  as CMU's ``02.asf`` for ``02_01.amc``, or the only ``.asf`` there), or an ``.asf`` file
  with every ``.amc`` beside it that belongs to it; lengths in the ASF's unit, the frame
  rate `fps` (AMC files do not store it);
- a folder: every such file in it (not in subfolders), in name order.

Each BVH or AMC file is one trial named by its file name. Its action label comes from
`labels`: a CSV file with columns ``file`` and ``label`` (a file given by its name, with
or without the suffix), or a regular expression whose first group, searched in the file
name without suffix, is the label (``"^([a-z]+)_"`` for ``walk_01.bvh``); without it every
file gets label 1. A model's label table (`label_names`) gives the names their numbers.

:func:`split_segments` cuts long recordings into segments of a stated length, so that a
single recording can be fitted. The segments of one take share its group, so the folds
of :func:`~nnrls.evaluation.selection.fold_indices` never split a take between fitting
and held-out trials; only a single take (one group) is split into folds of segments,
which makes its selection optimistic.

Examples
--------
>>> import tempfile, pathlib
>>> from nnrls.data import generate_ti
>>> with tempfile.TemporaryDirectory() as tmp:
...     csv = pathlib.Path(tmp) / "mine.csv"
...     generate_ti(trials_per_class=2, seed=0).to_pandas().to_csv(csv, index=False)
...     rec = read_recordings(csv)
>>> len(rec.trajectories), [p.name for p in rec.files]
(4, ['mine.csv'])
>>> len(split_segments(rec.trajectories, 2.0, need=7))
12
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validation import check_range
from .glitches import clean_positions
from .labelling import _label_map
from .readers import read_asf_amc, read_bvh, read_bvh_joints, read_csv, same_rate
from .trajectory import Trajectory, TrajectorySet

__all__ = ["SUFFIXES", "Recordings", "read_recordings", "same_rate", "sha256", "split_segments"]

#: The file kinds :func:`read_recordings` reads.
SUFFIXES = (".csv", ".bvh", ".amc", ".asf")


@dataclass(frozen=True)
class Recordings:
    """Trajectories read by :func:`read_recordings`, and the files they came from."""

    trajectories: TrajectorySet
    files: tuple[Path, ...]


def sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files(path: Path) -> list[Path]:
    if path.is_dir():
        found = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES)
        asf = [p for p in found if p.suffix.lower() == ".asf"]
        found = [p for p in found if p.suffix.lower() != ".asf"]
        if not found:
            raise ValueError(
                f"the folder {path} holds no .csv, .bvh or .amc files"
                + (" (only skeletons, .asf)" if asf else "")
            )
        return found
    if not path.exists():
        raise FileNotFoundError(f"no such data file or folder: {path}")
    suffix = path.suffix.lower()
    if suffix == ".asf":
        amc = sorted(q for q in path.parent.glob("*.amc") if _skeleton(q) == path)
        if not amc:
            raise ValueError(f"{path}: no .amc takes of this skeleton beside it")
        return amc
    if suffix not in SUFFIXES:
        raise ValueError(f"{path}: not a .csv, .bvh, .amc or .asf file (or a folder of them)")
    return [path]


def _skeleton(amc: Path) -> Path | None:
    asfs = sorted(amc.parent.glob("*.asf"))
    own = [a for a in asfs if amc.stem.startswith(a.stem)]
    if own:
        return max(own, key=lambda a: len(a.stem))
    return asfs[0] if len(asfs) == 1 else None


def _labels_of(files: list[Path], labels: str | Path | None) -> dict[Path, str] | None:
    if labels is None:
        return None
    spec = Path(labels)
    if spec.suffix.lower() == ".csv" and not spec.is_file():
        raise ValueError(
            f"no such labels file: {spec} (--labels takes a CSV of file, label or a pattern of "
            "the file names with one group, e.g. '^take_([a-z]+)_')"
        )
    if spec.suffix.lower() == ".csv":
        import pandas as pd

        try:
            table = pd.read_csv(spec, dtype=str, keep_default_na=False)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise ValueError(f"{spec} is not a readable CSV file: {exc}") from exc
        if list(table.columns[:2]) != ["file", "label"]:
            raise ValueError(
                f"{spec}: a label table needs the columns file, label; found {list(table.columns)}"
            )
        by_name: dict[str, str] = {}
        for line, (f, lab) in enumerate(zip(table["file"], table["label"], strict=True), 2):
            if not f.strip() or not lab.strip():
                raise ValueError(f"{spec}, line {line}: an empty file or label cell")
            by_name[f.strip()] = lab.strip()
        out = {}
        for p in files:
            lab_ = by_name.get(p.name, by_name.get(p.stem))
            if lab_ is None:
                raise ValueError(
                    f"{spec} gives no label for {p.name}: add a line '{p.name},LABEL' (every "
                    "file read needs one), or move the file out of the folder"
                )
            out[p] = lab_
        return out
    try:
        pattern = re.compile(str(labels))
    except re.error as exc:
        raise ValueError(
            f"labels {labels!r} is neither a CSV file of file names and labels nor a valid "
            f"regular expression ({exc})"
        ) from exc
    if pattern.groups < 1:
        raise ValueError(f"the label pattern {labels!r} needs a group, as in '^([a-z]+)_'")
    out = {}
    for p in files:
        m = pattern.search(p.stem)
        if m is None or not m.group(1):
            raise ValueError(f"the label pattern {labels!r} does not match the file {p.name}")
        out[p] = m.group(1)
    return out


def read_recordings(
    path: str | Path,
    *,
    fps: float | None = None,
    joint: str | None = None,
    unit: float | None = None,
    labels: str | Path | None = None,
    resample: bool = False,
    label_names: Mapping[int, str] | None = None,
    default_fps: float | None = None,
) -> Recordings:
    """Trajectories from a CSV, BVH or ASF/AMC file or a folder of them (see the module).

    `fps` is the user's rate, checked against what the files say; `default_fps` (a
    model's rate) is used only where a file says nothing (a CSV without ``t``, AMC).

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    ValueError
        On anything the files or options get wrong, naming the file (and the line).
    """
    p = Path(path)
    if unit is not None:
        check_range("unit", unit, 0.0, np.inf, low_open=True, high_open=True)
    files = _files(p)
    kinds = {f.suffix.lower() for f in files}
    if labels is not None and kinds == {".csv"}:
        raise ValueError("--labels is for BVH and AMC files: a CSV names its labels itself")
    if joint is not None and kinds == {".csv"}:
        raise ValueError("--joint is for BVH and AMC files: a CSV holds one joint's positions")
    file_labels = _labels_of([f for f in files if f.suffix.lower() != ".csv"], labels)
    named = {f: lab for f, lab in (file_labels or {}).items()}
    to_int, names = _label_map(list(named.values()) or [1], label_names)
    out: list[Trajectory] = []
    for f in files:
        suffix = f.suffix.lower()
        if suffix == ".csv":
            scaled = unit is not None and unit != 1.0  # cleaned in metres, after scaling
            ts = read_csv(f, fps=fps, resample=resample, label_names=label_names,
                          default_fps=default_fps, clean=not scaled)  # fmt: skip
            for tr in ts:
                tid = tr.trial_id if len(files) == 1 else f"{f.stem}/{tr.trial_id}"
                pos, meta = tr.positions * (unit or 1.0), dict(tr.meta)
                if scaled and tr.fps:
                    pos, report = clean_positions(pos, tr.fps, tid)
                    meta = tr.meta_from(report.trimmed_start)
                if len(pos):
                    out.append(dataclasses.replace(tr, positions=pos, trial_id=tid, source=str(f),
                                                   meta=meta))  # fmt: skip
            continue
        lab = to_int[named[f]] if f in named else 1
        name = names.get(lab, "")
        if joint is None:
            raise ValueError(f"{f}: give the joint to forecast with --joint NAME ({_joints(f)})")
        if suffix == ".bvh":
            tr = read_bvh(f, joint=joint, label=lab, label_name=name,
                          unit=0.01 if unit is None else unit)  # fmt: skip
            if fps is not None and tr.fps is not None and not same_rate(fps, tr.fps):
                raise ValueError(f"{f} is at {tr.fps:.6g} fps (its Frame Time), not --fps {fps:g}")
        else:
            asf = _skeleton(f)
            if asf is None:
                raise ValueError(f"{f}: no skeleton (.asf) beside it whose name starts {f.stem}")
            if unit is not None:
                raise ValueError(f"{f}: ASF/AMC lengths are in the ASF's own unit; drop --unit")
            rate = fps if fps is not None else default_fps
            if rate is None:
                raise ValueError(f"{f}: AMC files do not store their frame rate: give --fps")
            tr = read_asf_amc(asf, f, joint=joint, label=lab, label_name=name, fps=rate)
        out.append(tr)
    return Recordings(TrajectorySet(out, p.stem), tuple(files))


def _joints(f: Path) -> str:
    try:
        if f.suffix.lower() == ".bvh":
            _, names, _ = read_bvh_joints(f)
            return "its joints: " + ", ".join(n for n in names if not n.endswith("_end"))
        from .asfamc import read_asf

        asf = _skeleton(f)
        return "its joints: " + ", ".join(read_asf(asf).order) if asf else "no skeleton found"
    except (OSError, ValueError) as exc:
        return f"its joints could not be read: {exc}"


def split_segments(ts: TrajectorySet, seconds: float, *, need: int) -> TrajectorySet:
    """Each trajectory of `ts` cut into consecutive segments of `seconds` (trial ids
    ``name#1``, ``name#2``, ...); a remainder of at least `need` frames is kept as a
    shorter last segment. The segments of one take share its group
    (``meta["group"]``, :func:`~nnrls.data.trial_group`), so that grouped
    cross-validation keeps them on one side of every fold.

    Raises
    ------
    ValueError
        If a segment would be shorter than `need` frames (the message gives the shortest
        length that works).
    """
    check_range("seconds", seconds, 0.0, np.inf, low_open=True, high_open=True)
    from . import trial_group

    out = []
    for tr in ts:
        # the segments of one take are one unit of generalization: grouped selection
        # (fold_indices) never puts segments of one take on both sides of a fold
        group = trial_group(tr)
        rate = tr.fps or 30.0
        n = round(seconds * rate)
        if n < need:
            raise ValueError(
                f"segments of {seconds:g} s are {n} frame{'' if n == 1 else 's'} at {rate:g} "
                "fps; the method needs "
                f"at least {need} frames a segment: use --segment {need / rate:.3g} or more"
            )
        starts = list(range(0, len(tr), n))
        for i, s in enumerate(starts):
            piece = tr.positions[s : s + n]
            if len(piece) < need:
                continue
            at = {**tr.meta_from(s), "group": group}
            out.append(dataclasses.replace(tr, positions=piece, trial_id=f"{tr.trial_id}#{i + 1}",
                                           timestamps=None, meta=at))  # fmt: skip
    return TrajectorySet(out, ts.name)
