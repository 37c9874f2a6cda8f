r"""Acclaim ASF/AMC motion capture (the CMU database) and forward kinematics.

An ASF file gives the skeleton: for each bone a direction (world frame, rest pose), a
length, an ``axis`` (Euler angles and their order) and its degrees of freedom; an AMC
file gives, per frame, the root translation and every bone's Euler angles. With
:math:`C_b` the rotation of bone b's axis and :math:`M_b` the rotation of the frame's
angles (both composed so that the first listed axis is applied first, e.g.
:math:`R_z R_y R_x` for ``XYZ``), the global rotation and the end point of bone b, child
of p, are

.. math::

    R_b = R_p\, C_b M_b C_b^{-1}, \qquad x_b = x_p + R_b\, \ell_b d_b ,

and the root is at the AMC translation with :math:`R_{root} = C_r M_r C_r^{-1}`. Joint
j of the output is the end point of bone j (the root first, bones in file order), as
in the authors' ``run.mat``. Lengths are converted to metres with the ASF's
``:units length`` (``1 / length`` inches per unit).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray
from .bvh_text import _is_number

__all__ = ["Bone", "Skeleton", "forward_kinematics", "read_amc", "read_asf"]

INCH = 0.0254


@dataclass
class Bone:
    """One ASF bone."""

    name: str
    direction: FloatArray
    length: float
    axis: FloatArray  #: degrees
    axis_order: str
    dof: tuple[str, ...]
    parent: str | None = None
    children: list[str] = field(default_factory=list)


@dataclass
class Skeleton:
    """An ASF skeleton: bones in file order, the root first."""

    name: str
    bones: dict[str, Bone]
    order: list[str]
    length_unit: float  #: metres per ASF length unit
    root_order: tuple[str, ...]
    root_axis_order: str

    @property
    def joint_names(self) -> list[str]:
        """Joint names, the root first, in the order of :func:`forward_kinematics`."""
        return list(self.order)

    def joint_index(self, name: str) -> int:
        """Index of joint `name` in :attr:`joint_names`."""
        try:
            return self.order.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r}; joints are {self.order}") from None


def _rot(axis: str, deg: float) -> FloatArray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler(angles_deg: FloatArray, order: str) -> FloatArray:
    """Rotation that applies the axes of `order` in turn (``XYZ``: Rz @ Ry @ Rx)."""
    R = np.eye(3)
    for ax, ang in zip(order.upper(), angles_deg, strict=True):
        R = _rot(ax, float(ang)) @ R
    return R


def _euler_batch(angles_deg: FloatArray, order: str) -> FloatArray:
    """Rotations for many frames, angles (T, 3) in the columns of `order`."""
    T = angles_deg.shape[0]
    R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
    for j, ax in enumerate(order.upper()):
        a = np.deg2rad(angles_deg[:, j])
        c, s = np.cos(a), np.sin(a)
        Q = np.zeros((T, 3, 3))
        i0, i1 = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[ax]
        k = 3 - i0 - i1
        Q[:, k, k] = 1.0
        Q[:, i0, i0] = c
        Q[:, i1, i1] = c
        Q[:, i0, i1] = -s
        Q[:, i1, i0] = s
        R = Q @ R
    return R


def _field(path: Any, number: int, name: str, tokens: list[str], n: int) -> list[float]:
    """`n` finite numbers of sane size from `tokens`, or a ValueError naming the file, the
    line and the field."""
    at = f"{path}, line {number}, field {name}"
    if len(tokens) < n:
        raise ValueError(f"{at}: {n} number{'s' if n > 1 else ''} needed, got {len(tokens)}")
    try:
        vals = [float(v) for v in tokens[:n]]
    except ValueError:
        bad = next(v for v in tokens[:n] if not _is_number(v))
        raise ValueError(f"{at}: {bad!r} is not a number") from None
    if not all(abs(v) <= MAX_MAGNITUDE for v in vals):
        raise ValueError(
            f"{at}: must be finite with magnitude at most {MAX_MAGNITUDE:g}, got {tokens[:n]}"
        )
    return vals


_ROOT_DOFS = ("TX", "TY", "TZ", "RX", "RY", "RZ")
_BONE_DOFS = ("rx", "ry", "rz")  # what forward_kinematics turns


def _fields_of(path: Any, number: int, field: str, names: Any, known: tuple[str, ...]) -> None:
    odd = [t for t in names if t not in known]
    if odd:
        raise ValueError(
            f"{path}, line {number}, field {field}: unknown {odd}, known {list(known)}"
        )


def _axes_of(path: Any, number: int, field: str, order: str) -> None:
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(
            f"{path}, line {number}, field {field}: the order must be X, Y and Z once each, "
            f"got {order!r}"
        )


def read_asf(path: str | Path) -> Skeleton:
    """Parse an ASF file; errors name the file, the line and the field."""
    lines = Path(path).read_text(errors="replace").splitlines()
    name = ""
    length_scale = 1.0
    root_order: tuple[str, ...] = ("TX", "TY", "TZ", "RX", "RY", "RZ")
    root_axis = "XYZ"
    bones: dict[str, Bone] = {}
    order = ["root"]
    section = ""
    cur: dict[str, object] = {}
    for number, raw in enumerate(lines, 1):
        try:
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            if line.startswith(":"):
                parts = line.split()
                section = parts[0][1:]
                if section == "name" and len(parts) > 1:
                    name = parts[1]
                continue
            tok = line.split()
            if section == "units" and tok[0] == "length":
                length_scale = _field(path, number, "length", tok[1:], 1)[0]
                if length_scale <= 0:
                    raise ValueError(
                        f"{path}, line {number}, field length: must be positive, got "
                        f"{length_scale:g}"
                    )
            elif section == "root":
                if tok[0] == "order":
                    root_order = tuple(t.upper() for t in tok[1:])
                    _fields_of(path, number, "order", root_order, _ROOT_DOFS)
                elif tok[0] == "axis":
                    root_axis = tok[1].upper()
                    _axes_of(path, number, "axis", root_axis)
            elif section == "bonedata":
                if tok[0] == "begin":
                    cur = {"dof": ()}
                elif tok[0] == "end":
                    lacking = [k for k in ("name", "direction", "length") if k not in cur]
                    if lacking:
                        raise ValueError(
                            f"{path}, line {number}: the bone ends without {', '.join(lacking)}"
                        )
                    axis = np.asarray(cur.get("axis", np.zeros(3)), dtype=float)
                    bone = Bone(
                        name=str(cur["name"]),
                        direction=np.asarray(cur["direction"], dtype=float),
                        length=float(cur["length"]),  # type: ignore[arg-type]
                        axis=axis,
                        axis_order=str(cur.get("axis_order", "XYZ")),
                        dof=tuple(str(d) for d in cur["dof"]),  # type: ignore[attr-defined]
                    )
                    bones[bone.name] = bone
                    order.append(bone.name)
                elif tok[0] == "name":
                    cur["name"] = tok[1]
                elif tok[0] == "direction":
                    cur["direction"] = _field(path, number, "direction", tok[1:], 3)
                elif tok[0] == "length":
                    cur["length"] = _field(path, number, "length", tok[1:], 1)[0]
                    if cur["length"] < 0:  # type: ignore[operator]
                        raise ValueError(f"{path}, line {number}, field length: must be >= 0")
                elif tok[0] == "axis":
                    cur["axis"] = _field(path, number, "axis", tok[1:4], 3)
                    cur["axis_order"] = tok[4].upper() if len(tok) > 4 else "XYZ"
                    _axes_of(path, number, "axis", str(cur["axis_order"]))
                elif tok[0] == "dof":
                    cur["dof"] = tuple(t.lower() for t in tok[1:])
                    _fields_of(path, number, "dof", cur["dof"], _BONE_DOFS)
            elif section == "hierarchy":
                if tok[0] in ("begin", "end"):
                    continue
                parent, *children = tok
                for child in children:
                    if child not in bones:
                        raise ValueError(
                            f"{path}, line {number}: the hierarchy names unknown bone {child!r}"
                        )
                    if parent != "root" and parent not in bones:
                        raise ValueError(
                            f"{path}, line {number}: the hierarchy names unknown bone {parent!r}"
                        )
                    bones[child].parent = parent
                    if parent != "root":
                        bones[parent].children.append(child)
        except (ValueError, IndexError, KeyError) as exc:
            if isinstance(exc, ValueError) and str(exc).startswith(str(path)):
                raise
            raise ValueError(
                f"{path}, line {number}: cannot read {raw.strip()!r} ({exc})"
            ) from exc
    if len(order) == 1:
        raise ValueError(f"{path}: no bones (no :bonedata section); is it an ASF file?")
    bones["root"] = Bone("root", np.zeros(3), 0.0, np.zeros(3), root_axis, ())
    missing = [b for b in order[1:] if bones[b].parent is None]
    if missing:
        raise ValueError(f"{path}: bones without a parent in :hierarchy: {missing}")
    return Skeleton(name, bones, order, INCH / length_scale, root_order, root_axis)


def read_amc(path: str | Path) -> list[dict[str, FloatArray]]:
    """Parse an AMC file into one ``{bone: values}`` dict per frame.

    Errors name the file, the line and the bone (the field) of a value that is not a
    finite number of magnitude at most :data:`~nnrls._validation.MAX_MAGNITUDE`.
    """
    return read_amc_lines(path)[0]


def read_amc_lines(
    path: str | Path,
) -> tuple[list[dict[str, FloatArray]], list[dict[str, int]]]:
    """:func:`read_amc`, with the line number of every ``{bone: values}`` entry."""
    frames: list[dict[str, FloatArray]] = []
    where: list[dict[str, int]] = []
    cur: dict[str, FloatArray] | None = None
    first = 1
    for number, raw in enumerate(Path(path).read_text(errors="replace").splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#") or line.startswith(":"):
            continue
        tok = line.split()
        if len(tok) == 1 and tok[0].isdigit():
            first = first if frames else int(tok[0])  # frames count up by one from the first
            if int(tok[0]) != first + len(frames):
                raise ValueError(
                    f"{path}, line {number}: frame {tok[0]} where frame {first + len(frames)} "
                    "is due (frames missing, repeated or out of order: the file is damaged)"
                )
            cur = {}
            frames.append(cur)
            where.append({})
            continue
        at = f"{path}, line {number}"
        if cur is None:
            raise ValueError(f"{at}: values before the first frame number: {line!r}")
        if tok[0] in cur:
            raise ValueError(f"{at}, bone {tok[0]!r}: a second line for it in frame {len(frames)}")
        try:
            values = np.array([float(v) for v in tok[1:]])
        except ValueError:
            bad = next(v for v in tok[1:] if not _is_number(v))
            raise ValueError(f"{at}, bone {tok[0]!r}: {bad!r} is not a number") from None
        if not (np.abs(values) <= MAX_MAGNITUDE).all():
            raise ValueError(
                f"{at}, bone {tok[0]!r}: values must be finite numbers of magnitude at most "
                f"{MAX_MAGNITUDE:g}, got {tok[1:]}"
            )
        cur[tok[0]] = values
        where[-1][tok[0]] = number
    return frames, where


def check_amc(
    skeleton: Skeleton, frames: list[dict[str, FloatArray]], where: list[dict[str, int]], path: Any
) -> None:
    """Raise ValueError (naming the file, line and bone) unless every frame of an AMC
    file fits the skeleton: the root in every frame, each bone with one value per dof."""
    for i, f in enumerate(frames):
        if "root" not in f:
            raise ValueError(f"{path}: frame {i + 1} has no root line")
        for name, vals in f.items():
            want = len(skeleton.root_order) if name == "root" else None
            if name != "root":
                bone = skeleton.bones.get(name)
                if bone is None:
                    raise ValueError(
                        f"{path}, line {where[i][name]}: bone {name!r} is not in the skeleton"
                    )
                want = len(bone.dof)
            if vals.size != want:
                raise ValueError(
                    f"{path}, line {where[i][name]}, bone {name!r}: {vals.size} values, the "
                    f"skeleton gives it {want} degrees of freedom"
                )


@overload
def forward_kinematics(
    skeleton: Skeleton, frames: list[dict[str, FloatArray]], *, rotations: Literal[False] = ...
) -> FloatArray: ...


@overload
def forward_kinematics(
    skeleton: Skeleton, frames: list[dict[str, FloatArray]], *, rotations: Literal[True]
) -> tuple[FloatArray, FloatArray]: ...


def forward_kinematics(
    skeleton: Skeleton, frames: list[dict[str, FloatArray]], *, rotations: bool = False
) -> FloatArray | tuple[FloatArray, FloatArray]:
    """Positions of every joint in every frame, (T, n_joints, 3), metres.

    Joint order is :attr:`Skeleton.joint_names` (the root, then bones in file order);
    a bone's joint is its end point. With ``rotations=True`` also the global rotation
    :math:`R_b` of every bone, (T, n_joints, 3, 3).
    """
    T = len(frames)
    sk = skeleton
    idx = {name: i for i, name in enumerate(sk.order)}
    pos = np.zeros((T, len(sk.order), 3))
    rot = np.zeros((T, len(sk.order), 3, 3))
    root_vals = np.array([f["root"] for f in frames])
    trans = np.zeros((T, 3))
    angles = np.zeros((T, 3))
    for j, ch in enumerate(sk.root_order):
        if ch.startswith("T"):
            trans[:, "XYZ".index(ch[1])] = root_vals[:, j]
        else:
            angles[:, "XYZ".index(ch[1])] = root_vals[:, j]
    C = euler(sk.bones["root"].axis, sk.root_axis_order)
    rot_order = "".join(ch[1] for ch in sk.root_order if ch.startswith("R"))
    ang_cols = np.column_stack(["XYZ".index(a) for a in rot_order]).ravel()
    M = _euler_batch(angles[:, ang_cols], rot_order)
    rot[:, 0] = C @ M @ C.T
    pos[:, 0] = trans
    for name in sk.order[1:]:
        bone = sk.bones[name]
        b = idx[name]
        p = idx[bone.parent or "root"]
        dof_order = "".join(d[1].upper() for d in bone.dof if d.startswith("r"))
        if dof_order:
            vals = np.array([f.get(name, np.zeros(len(bone.dof))) for f in frames])
            rcols = [i for i, d in enumerate(bone.dof) if d.startswith("r")]
            L = _euler_batch(vals[:, rcols], dof_order)
        else:
            L = np.broadcast_to(np.eye(3), (T, 3, 3))
        Cb = euler(bone.axis, bone.axis_order)
        rot[:, b] = rot[:, p] @ (Cb @ L @ Cb.T)
        pos[:, b] = pos[:, p] + rot[:, b] @ (bone.length * bone.direction)
    out: FloatArray = pos * sk.length_unit
    return (out, rot) if rotations else out
