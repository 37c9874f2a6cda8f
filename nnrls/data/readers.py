"""Your own data: trajectories from CSV, pandas, ASF/AMC and BVH files.

The long format
---------------
One row per frame, with the columns

``trial``
    the trial's name (any string or integer; one trial is one recording);
``frame``
    the frame index within the trial (integers; a gap in the numbers is missing
    frames);
``x, y, z``
    the joint's position in metres (empty or NaN: a missing frame);
``label``
    the action label, constant within a trial: integers, or strings, which are mapped
    to 1, 2, ... in sorted order (the names are kept in each trajectory's
    ``label_name`` and in the set's ``label_names``);
``t`` (optional)
    seconds since the trial's start. Without it the frame rate is `fps`. Trials whose
    timestamps are not evenly spaced (within 1 % of the median step) are resampled to
    the median rate by linear interpolation with ``resample=True``, and rejected with a
    message naming the trial otherwise.

:meth:`~nnrls.data.TrajectorySet.to_pandas` writes the same columns (plus
``label_name``), so :func:`from_pandas` and ``to_pandas`` are inverses. Impossible
frames (:mod:`nnrls.data.glitches`) are trimmed or marked missing, with a warning.

Examples
--------
>>> import pandas as pd
>>> df = pd.DataFrame({
...     "trial": ["a"] * 4 + ["b"] * 4,
...     "frame": [0, 1, 2, 3] * 2,
...     "x": np.linspace(0, 0.1, 8), "y": 1.0, "z": 0.5,
...     "label": ["reach"] * 4 + ["wave"] * 4,
... })
>>> ts = from_pandas(df, fps=30.0)
>>> [(tr.trial_id, tr.label, tr.label_name) for tr in ts]
[('a', 1, 'reach'), ('b', 2, 'wave')]
>>> from_pandas(ts.to_pandas()).to_pandas().equals(ts.to_pandas())
True
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray, check_range
from .asfamc import check_amc, forward_kinematics, read_amc_lines, read_asf
from .bvh_text import parse_bvh
from .glitches import clean_positions
from .labelling import _first, _label_map, label_column
from .trajectory import Trajectory, TrajectorySet

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "REQUIRED_COLUMNS",
    "from_pandas",
    "read_asf_amc",
    "read_bvh",
    "read_bvh_joints",
    "read_csv",
]

#: The columns of the long format (``t`` is optional).
REQUIRED_COLUMNS = ("trial", "frame", "x", "y", "z", "label")


#: Frame rates a recording may have (frames per second).
FPS_RANGE = (1e-3, 1e6)


def same_rate(a: float, b: float) -> bool:
    """Whether two frame rates agree within 0.1 % (a BVH ``Frame Time: 0.0333333`` is 30).

    >>> same_rate(30.00003, 30.0), same_rate(25.0, 30.0)
    (True, False)
    """
    return abs(a - b) <= 1e-3 * max(abs(a), abs(b))


def check_fps(fps: Any, name: str = "fps") -> float:
    """A frame rate within :data:`FPS_RANGE`, or a TypeError/ValueError naming it.

    >>> check_fps(30)
    30.0
    """
    return check_range(name, fps, *FPS_RANGE)


def _regular(t: FloatArray, frames: FloatArray, trial: str, resample: bool) -> tuple[float, bool]:
    """The frame rate of timestamps `t` at frame numbers `frames`, and whether they need
    resampling."""
    if t.size < 2:
        raise ValueError(
            f"trial {trial!r}: its t column has {t.size} value(s), too few to tell the frame "
            "rate: fill it, or drop it and give the rate (fps=..., --fps)"
        )
    dt = np.diff(t) / np.diff(frames)  # seconds per frame, across gaps too
    if not (dt > 0).all():
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise ValueError(f"trial {trial!r}: t must increase (frame {i}: {t[i]} after {t[i - 1]})")
    step = float(np.median(dt))
    if step > 1.0:  # a second a frame: a t column in milliseconds (or frame numbers)
        raise ValueError(
            f"trial {trial!r}: its t column steps {step:.4g} s a frame ({1 / step:.3g} fps); "
            "t is in seconds: if it holds milliseconds, divide it by 1000 (or drop the t "
            "column and give the rate, fps=..., --fps)"
        )
    irregular = bool(np.max(np.abs(dt - step)) > 0.01 * step)
    if irregular and not resample:
        raise ValueError(
            f"trial {trial!r}: timestamps are not evenly spaced (steps from {dt.min():.4g} "
            f"to {dt.max():.4g} s, median {step:.4g} s); resample them to one rate "
            "(resample=True, or `--resample` on the command line) or fix the file"
        )
    return 1.0 / step, irregular


def from_pandas(
    df: pd.DataFrame,
    *,
    fps: float | None = None,
    name: str = "data",
    resample: bool = False,
    clean: bool = True,
    label_names: Mapping[int, str] | None = None,
    default_fps: float | None = None,
) -> TrajectorySet:
    """Trajectories from a DataFrame in the long format (see the module).

    Parameters
    ----------
    df : pandas.DataFrame
        Columns ``trial, frame, x, y, z, label`` and optionally ``t``, ``label_name``
        and ``group`` (the unit of generalization a trial belongs to: a person, a style,
        a take; the selection's folds keep each group whole).
    fps : float, optional
        Frame rate when there is no ``t`` column (required then).
    name : str
        Name of the set.
    resample : bool
        Resample unevenly timed trials to their median rate (else they raise).
    clean : bool
        Trim or mark missing the impossible frames (:mod:`nnrls.data.glitches`).
    label_names : mapping of int to str, optional
        A model's label table (``pred.labels``): names are given its numbers, whatever
        names the data hold and in any order; names it lacks get numbers after its
        largest (:mod:`nnrls.predictors.labels`).
    default_fps : float, optional
        The rate to assume when there is no ``t`` column and no `fps` (a model's rate);
        unlike `fps` it is never held against the ``t`` column.
    """
    import pandas as pd

    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"df must be a pandas DataFrame, got {type(df).__name__}")
    twice = sorted({str(c) for c in df.columns[df.columns.duplicated()]})
    if twice:
        raise ValueError(f"the data name the columns {twice} more than once; keep one of each")
    odd = next((v for v in df["label"] if not isinstance(v, str | int | float | np.number)),
               None) if "label" in df.columns else None  # fmt: skip
    if odd is not None:
        raise ValueError(f"column 'label' must hold integers or names, got {type(odd).__name__}")
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(
            f"the data need the columns {list(REQUIRED_COLUMNS)} (and optionally t); "
            f"missing {missing}, found {list(df.columns)}"
        )
    has_t = "t" in df.columns
    if not has_t and fps is None:
        fps = default_fps
    if not has_t and fps is None:
        raise ValueError("the data have no t column: give the frame rate (fps=..., --fps)")
    if fps is not None:
        fps = check_fps(fps)
    if len(df) == 0:
        raise ValueError("the data have no rows")
    for c in ("x", "y", "z", "frame") + (("t",) if has_t else ()):
        col = df[c]
        if (
            not pd.api.types.is_numeric_dtype(col)
            or pd.api.types.is_bool_dtype(col)
            or pd.api.types.is_complex_dtype(col)
        ):
            raise ValueError(f"column {c!r} must hold real numbers, got {col.dtype}")
        values = col.to_numpy(dtype=float)
        if np.isinf(values).any():
            raise ValueError(f"column {c!r}, row {_first(np.isinf(values), df)}: infinite value")
        if (np.abs(values) > MAX_MAGNITUDE).any():
            row = _first(np.abs(values) > MAX_MAGNITUDE, df)
            raise ValueError(f"column {c!r}, row {row}: magnitude above {MAX_MAGNITUDE:g}")
    if df["frame"].isna().any():
        raise ValueError(f"column 'frame', row {_first(df['frame'].isna(), df)}: empty cell")
    blank = df["trial"].isna() | (df["trial"].astype(str).str.strip() == "")
    if blank.any():
        raise ValueError(f"column 'trial', row {_first(blank, df)}: empty cell (name every trial)")
    by = label_column(df, label_names)  # names through a model's table, where they are given
    to_int, names = _label_map(df[by].tolist(), label_names)
    if "label_name" in df.columns and not names:
        names = {
            int(to_int[lab]): str(n)
            for lab, n in zip(df["label"], df["label_name"], strict=True)
            if isinstance(n, str) and n
        }
    out = []
    for trial, g in df.groupby("trial", sort=False):
        tid = str(trial)
        g = g.sort_values("frame", kind="stable")
        frame = g["frame"].to_numpy()
        odd = ~np.equal(np.mod(frame, 1), 0) | (np.abs(frame) > 2**52)
        if odd.any():
            raise ValueError(
                f"column 'frame', row {_first(odd, g)}: trial {tid!r}: frame must hold "
                f"integers (of sane size), got {float(frame[odd][0])!r}"
            )
        frame = frame.astype(np.int64)
        same = np.diff(frame) == 0
        if same.any():
            rows = g.index[np.flatnonzero(same)[0] : np.flatnonzero(same)[0] + 2].tolist()
            raise ValueError(
                f"column 'frame', row {rows[1]}: trial {tid!r}: frame "
                f"{frame[1:][same][0]} repeats (first at row {rows[0]})"
            )
        labels = g[by].unique()
        if len(labels) != 1:
            changed = (g[by] != g[by].iloc[0]).to_numpy()
            raise ValueError(
                f"column {by!r}, row {_first(changed, g)}: trial {tid!r}: the label changes "
                f"within the trial ({list(labels)})"
            )
        T = int(frame[-1] - frame[0] + 1)
        if 100 * len(frame) + 1000 < T:
            raise ValueError(
                f"trial {tid!r}: its frame numbers span {T} frames but it has {len(frame)} "
                "rows; fix the frame column (a gap is missing frames)"
            )
        P = np.full((T, 3), np.nan)
        P[frame - frame[0]] = g[["x", "y", "z"]].to_numpy(dtype=float)
        rate = fps
        if has_t:
            t = np.full(T, np.nan)
            t[frame - frame[0]] = g["t"].to_numpy(dtype=float)
            known = np.isfinite(t)
            at = np.flatnonzero(known).astype(float)
            rate, irregular = _regular(t[known], at, tid, resample)
            if fps is not None and not same_rate(rate, fps):
                raise ValueError(
                    f"trial {tid!r}: fps={fps:g} was given but its t column says {rate:.6g} "
                    "fps: drop one of the two (the t column, or --fps)"
                )
            rate = check_fps(rate, f"the frame rate of trial {tid!r} (from t)")
            if irregular:
                t0 = float(t[known][0])
                grid = t0 + np.arange(int(np.floor((t[known][-1] - t0) * rate + 1e-9)) + 1) / rate
                P = np.column_stack([np.interp(grid, t[known], P[known, i]) for i in range(3)])
        if rate is None:  # pragma: no cover - fps is checked above
            raise ValueError("no frame rate")
        start = int(frame[0])  # the file's number of the first frame kept
        time0 = None  # the file's time of row 0 of P (its first known t, back to row 0)
        if has_t:
            time0 = float(t[known][0])
            if not irregular:
                time0 -= int(np.flatnonzero(known)[0]) / rate
        if has_t and irregular:
            start += int(np.flatnonzero(known)[0])
        trimmed = 0
        if clean:
            P, report = clean_positions(P, rate, tid)
            trimmed = report.trimmed_start
        if len(P) == 0:
            continue
        lab = to_int[labels[0]]
        meta: dict[str, Any] = {"first_frame": start + trimmed}
        if not isinstance(labels[0], str):
            meta["label_given"] = "number"  # matched to a model's table by number
        if time0 is not None:
            meta["t0"] = time0 + trimmed / rate
            meta["resampled"] = bool(irregular)
        if "group" in g.columns:
            meta["group"] = str(g["group"].iloc[0])
        out.append(Trajectory(P, lab, tid, fps=rate, label_name=names.get(lab, ""), source=name,
                              meta=meta))  # fmt: skip
    return TrajectorySet(out, name)


def read_csv(
    path: str | Path,
    *,
    fps: float | None = None,
    resample: bool = False,
    clean: bool = True,
    label_names: Mapping[int, str] | None = None,
    default_fps: float | None = None,
    **read_kw: Any,
) -> TrajectorySet:
    """Trajectories from a CSV file in the long format (see the module and
    :func:`from_pandas`, which takes `label_names`); `read_kw` go to
    :func:`pandas.read_csv`. Errors name the file, and the line and column where a cell
    is at fault."""
    import pandas as pd

    p = Path(path)
    read_kw.setdefault("dtype", {"trial": str})  # ids as written: "001" and "01" are two trials
    try:
        df = pd.read_csv(p, **read_kw)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"no such data file: {p}") from exc
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p} is not a readable CSV file: {exc}") from exc
    df.index = pd.RangeIndex(2, len(df) + 2)  # the file's line numbers (1: the header)
    try:
        return from_pandas(df, fps=fps, name=p.stem, resample=resample, clean=clean,
                           label_names=label_names, default_fps=default_fps)  # fmt: skip
    except ValueError as exc:
        msg = str(exc).replace(", row ", ", line ").replace(" at row ", " at line ")
        raise ValueError(f"{p}: {msg}") from exc


def read_asf_amc(
    asf: str | Path,
    amc: str | Path,
    *,
    joint: str = "rwrist",
    label: int = 1,
    label_name: str = "",
    fps: float = 120.0,
    trial_id: str | None = None,
    clean: bool = True,
) -> Trajectory:
    """One joint of an ASF/AMC take, in metres (AMC files do not store the frame rate:
    CMU's is 120 Hz, the default)."""
    fps = check_fps(fps)
    sk = read_asf(asf)
    try:
        j = sk.joint_index(joint)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{asf}: no joint {joint!r}; the joints are {sk.order}") from exc
    frames, where = read_amc_lines(amc)
    check_amc(sk, frames, where, amc)
    if not frames:
        raise ValueError(f"{amc}: no frames (no frame numbers)")
    joints = forward_kinematics(sk, frames)
    tid = trial_id or Path(amc).stem
    start = 0
    if clean:
        joints, report = clean_positions(joints, fps, tid)
        start = report.trimmed_start
    return Trajectory(
        joints[:, j], label, tid, fps=fps, label_name=label_name, joint=joint, source=str(amc),
        meta={"first_frame": start},
    )  # fmt: skip


# ----------------------------------------------------------------------------- BVH
_AXES = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}


def read_bvh_joints(
    path: str | Path, *, unit: float = 0.01
) -> tuple[FloatArray, list[str], float]:
    """Every joint's position of a BVH file by forward kinematics.

    Returns ``(positions (T, J, 3) in metres, joint names, fps)``; `unit` is metres per
    file unit (BVH files are usually in centimetres: 0.01). Rotation channels compose
    in the order they are listed (intrinsic), as the format defines.
    """
    from scipy.spatial.transform import Rotation

    p = Path(path)
    check_range("unit", unit, 0.0, np.inf, low_open=True, high_open=True)
    try:
        text = p.read_text(errors="replace")
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"no such BVH file: {p}") from exc
    except (IsADirectoryError, PermissionError) as exc:
        raise ValueError(f"{p}: cannot read it ({exc.strerror})") from exc
    joints, frame_time, motion = parse_bvh(text.removeprefix("\ufeff"), p)  # a BOM is no text
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise ValueError(f"{p}: Frame Time must be positive, got {frame_time}")
    check_fps(1.0 / frame_time, f"{p}: the frame rate 1 / Frame Time")
    bad = next((j["name"] for j in joints if not np.isfinite(j.get("offset", 0.0)).all()), None)
    if bad is not None:
        raise ValueError(f"{p}: the OFFSET of joint {bad} is not finite")
    T = motion.shape[0]
    if T == 0:
        raise ValueError(f"{p}: the file holds no frames (Frames: 0)")
    glob_R = np.zeros((len(joints), T, 3, 3))
    glob_p = np.zeros((len(joints), T, 3))
    col = 0
    for i, j in enumerate(joints):
        ch = j.get("channels", [])
        vals = motion[:, col : col + len(ch)]
        col += len(ch)
        trans = np.tile(j.get("offset", np.zeros(3)), (T, 1))
        for k, c in enumerate(ch):
            if c.endswith("position"):
                trans[:, "XYZ".index(c[0].upper())] = vals[:, k]
        rot = [k for k, c in enumerate(ch) if c in _AXES]
        if rot:
            seq = "".join(_AXES[ch[k]] for k in rot)
            R = Rotation.from_euler(seq, vals[:, rot], degrees=True).as_matrix()
        else:
            R = np.tile(np.eye(3), (T, 1, 1))
        par = j["parent"]
        if par < 0:
            glob_p[i] = trans
            glob_R[i] = R
        else:
            glob_p[i] = glob_p[par] + np.einsum("tij,tj->ti", glob_R[par], trans)
            glob_R[i] = glob_R[par] @ R
    names = [j["name"] for j in joints]
    return glob_p.transpose(1, 0, 2) * unit, names, 1.0 / frame_time


def read_bvh(
    path: str | Path,
    *,
    joint: str,
    label: int = 1,
    label_name: str = "",
    unit: float = 0.01,
    trial_id: str | None = None,
    clean: bool = True,
) -> Trajectory:
    """One joint of a BVH file as a trajectory in metres (frame rate from the file)."""
    P, names, fps = read_bvh_joints(path, unit=unit)
    if joint not in names:
        raise ValueError(f"{path}: no joint {joint!r}; the joints are {names}")
    tid = trial_id or Path(path).stem
    joints, start = P, 0
    if clean:
        joints, report = clean_positions(P, fps, tid)
        start = report.trimmed_start
    return Trajectory(
        joints[:, names.index(joint)], label, tid, fps=fps, label_name=label_name,
        joint=joint, source=str(path), meta={"first_frame": start},
    )  # fmt: skip
