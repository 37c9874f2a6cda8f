"""The text of a BVH file parsed (:func:`parse_bvh`); :mod:`nnrls.data.readers` turns it
into positions. Errors name the file and the line, and for a MOTION value its frame,
joint and channel."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray

__all__ = ["parse_bvh"]

_CHANNELS = {f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}


def parse_bvh(text: str, path: Path) -> tuple[list[dict[str, Any]], float, FloatArray]:
    """The joints, frame time and motion of a BVH text; errors name the file and line."""
    lines = text.splitlines()
    tokens = [(tok, i + 1) for i, ln in enumerate(lines) for tok in ln.split()]
    pos = 0

    def fail(msg: str, at: int | None = None) -> ValueError:
        line = tokens[min(pos, len(tokens)) - 1][1] if at is None and tokens else at
        return ValueError(f"{path}, line {line}: {msg}")

    def take(what: str = "the HIERARCHY") -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise fail(f"the file ends inside {what}")
        pos += 1
        return tokens[pos - 1][0]

    def number(kind: type, what: str) -> Any:
        tok = take()
        try:
            return kind(tok)
        except ValueError:
            raise fail(f"{what} must be a number, got {tok!r}") from None

    if not tokens or take().upper() != "HIERARCHY":
        raise ValueError(f"{path}: not a BVH file (it does not start with HIERARCHY)")
    joints: list[dict[str, Any]] = []
    stack: list[int] = []
    opened = False
    while True:
        tok = take()
        if tok in ("ROOT", "JOINT"):
            if (tok == "ROOT") != (not stack):
                raise fail(f"{tok} {'inside a joint' if stack else 'outside the ROOT'}")
            joints.append({"name": take(), "parent": stack[-1] if stack else -1, "end": False})
            opened = False
        elif tok == "End":
            if not stack or take() != "Site":
                raise fail("'End' must be 'End Site' inside a joint")
            joints.append({"name": joints[stack[-1]]["name"] + "_end", "parent": stack[-1],
                           "end": True, "channels": []})  # fmt: skip
            opened = False
        elif tok == "{":
            if opened or not joints:
                raise fail("'{' without a joint before it")
            stack.append(len(joints) - 1)
            opened = True
        elif tok == "}":
            if not stack:
                raise fail("'}' without its '{'")
            stack.pop()
            opened = True
            if not stack:
                nxt = tokens[pos][0] if pos < len(tokens) else ""
                if nxt != "ROOT":
                    break
        elif tok == "OFFSET":
            if not stack:
                raise fail("OFFSET outside a joint")
            joint = joints[stack[-1]]
            if "offset" in joint:
                raise fail(f"a second OFFSET for {joint['name']}")
            joint["offset"] = np.array([number(float, "OFFSET") for _ in range(3)])
        elif tok == "CHANNELS":
            if not stack or joints[stack[-1]]["end"]:
                raise fail("CHANNELS outside a joint (or in an End Site)")
            n = number(int, "the number of CHANNELS")
            chans = [take() for _ in range(n)]
            bad = [c for c in chans if c not in _CHANNELS]
            if bad or n < 0:
                raise fail(f"unknown channels {bad} (known: Xposition ... Zrotation)")
            joints[stack[-1]]["channels"] = chans
        else:
            raise fail(f"unexpected {tok!r} in the HIERARCHY")
    if take("the MOTION header").upper() != "MOTION":
        raise fail("no MOTION section after the HIERARCHY")
    if take("the MOTION header") != "Frames:":
        raise fail("'Frames:' must follow MOTION")
    n_frames = number(int, "Frames:")
    if (take("the MOTION header"), take("the MOTION header")) != ("Frame", "Time:"):
        raise fail("'Frame Time:' must follow the number of frames")
    frame_time = number(float, "Frame Time:")
    if not 0.0 < frame_time <= MAX_MAGNITUDE:
        raise fail(f"Frame Time must be positive, got {frame_time}")
    n_ch = sum(len(j.get("channels", [])) for j in joints)
    first = tokens[pos][1] if pos < len(tokens) else len(lines) + 1
    numbered = [(first + i, ln.split()) for i, ln in enumerate(lines[first - 1 :]) if ln.strip()]
    for i, (at, row) in enumerate(numbered):
        if len(row) != n_ch:
            raise fail(
                f"frame {i + 1} has {len(row)} values, the HIERARCHY {n_ch} channels: each "
                "line of MOTION must hold one value per channel (a truncated or hand-edited "
                "file; export it again)",
                at,
            )
    if len(numbered) != n_frames:
        raise ValueError(
            f"{path}: 'Frames: {n_frames}' but {len(numbered)} frames follow (a truncated "
            f"file? set 'Frames:' to {len(numbered)} if the frames present are complete)"
        )
    rows = [row for _, row in numbered]
    cell: tuple[int, int] | None
    try:
        values = np.array(rows, dtype=float).reshape(n_frames, n_ch)
        ok = np.abs(values) <= MAX_MAGNITUDE
        where = np.argwhere(~ok)
        cell = None if ok.all() else (int(where[0, 0]), int(where[0, 1]))
    except ValueError:
        cell = next((r, k) for r, row in enumerate(rows) for k, v in enumerate(row)
                    if not _is_number(v))  # fmt: skip
    if cell is not None:
        fr, ch = cell
        fields = [(j["name"], name) for j in joints for name in j.get("channels", [])]
        raise fail(
            f"frame {fr + 1}, joint {fields[ch][0]}, channel {fields[ch][1]}: {rows[fr][ch]!r} "
            f"is not a finite number of magnitude at most {MAX_MAGNITUDE:g}",
            numbered[fr][0],
        )
    return joints, frame_time, values


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
