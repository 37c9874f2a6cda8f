"""Action labels of a file: integers or names, matched to a model's label table.

:func:`_label_map` numbers a file's labels (through a model's table where one is given);
:func:`label_column` says which column a model's named table matches: ``label_name``
where the file names every row (its numbers are then not used), else ``label``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["label_column"]


def _label_map(
    labels: Any, table: Mapping[int, str] | None = None
) -> tuple[dict[Any, int], dict[int, str]]:
    """Raw label -> integer, and integer -> name ('' for integer labels).

    With a model's `table` (integer -> name), names are matched through it; names it
    does not hold get new numbers after its largest (a predictor warns about them)."""
    values = list(dict.fromkeys(labels))
    for v in values:
        if isinstance(v, (bool, np.bool_)) or (isinstance(v, float) and not np.isfinite(v)):
            what = "an empty cell" if isinstance(v, float) else f"{v!r}"
            raise ValueError(f"column 'label' holds {what}; every row needs a label")
        if isinstance(v, str) and not v.strip():
            raise ValueError("column 'label' holds an empty name; every row needs a label")
    named = {k: n for k, n in (table or {}).items() if n}
    if all(isinstance(v, (int, np.integer)) for v in values):
        return {v: int(v) for v in values}, named
    if all(isinstance(v, (float, np.floating)) and float(v).is_integer() for v in values):
        return {v: int(v) for v in values}, named
    if not all(isinstance(v, str) for v in values):
        raise ValueError(
            "column 'label' mixes names and numbers; give every trial a name, or every "
            "trial an integer"
        )
    if table is not None:
        by_name = {n: k for k, n in table.items() if n}
        ids = dict(by_name)
        nxt = max(table, default=0) + 1
        for n in sorted(set(values) - set(by_name)):
            ids[n] = nxt
            nxt += 1
        names = {**dict(table), **{i: n for n, i in ids.items()}}
        return {v: ids[v] for v in values}, names
    names_sorted = sorted(values)
    ids = {n: i + 1 for i, n in enumerate(names_sorted)}
    return {v: ids[v] for v in values}, {i: n for n, i in ids.items()}


def _first(mask: Any, df: Any) -> Any:
    """The index label of the first True of `mask` (:func:`~nnrls.data.read_csv` makes it
    the line)."""
    return df.index[int(np.flatnonzero(np.asarray(mask))[0])]


def label_column(df: Any, label_names: Mapping[int, str] | None) -> str:
    """``"label_name"`` where a model's named table matches the file's names (every row
    named, never contradicting a text label), else ``"label"``; a ValueError names the
    row of an empty name or a contradiction."""
    by = "label"  # a model's named table matches a file's names (label_name, every row)
    if label_names and any(label_names.values()) and "label_name" in df.columns:
        _label_map(df["label"].tolist())  # the label column is checked all the same
        given = df["label_name"]
        blank = ~given.map(lambda n: isinstance(n, str) and bool(n.strip()))
        if blank.any():
            raise ValueError(
                f"column 'label_name', row {_first(blank, df)}: empty cell (the model matches "
                "labels by name: name every row, or drop the column to match by number)"
            )
        text = df["label"].map(lambda v: isinstance(v, str))
        clash = text & (df["label"].astype(str).str.strip() != given.str.strip())
        if clash.any():
            row = _first(clash, df)
            raise ValueError(
                f"row {row}: label {df['label'][row]!r} and label_name {given[row]!r} "
                "disagree (give one name, or drop one of the columns)"
            )
        by = "label_name"
    return by
