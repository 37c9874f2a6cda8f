"""A predictor's label table: action labels matched by name, never by their order.

A network reads the action label as a number. A model fitted on named labels keeps the
table it was fitted with (integer -> name, :meth:`~nnrls.predictors.Predictor.set_labels`;
``nnrls train`` and :func:`~nnrls.evaluation.fit.fit_method` set it), so that a later
file holding only some of the names, in any order, is run with the numbers the model
learnt: :meth:`~nnrls.predictors.Predictor.start` and
:meth:`~nnrls.predictors.Predictor.run_trial` take a name or a number, and
:func:`nnrls.data.read_csv` takes the table (``label_names=``).

A label that is not in the table (a name or a number the model never saw) warns once
per label and predictor, and runs as the model's **fallback label**: the label of most
training trials (the smallest such number on a tie). A predictor without a table takes
any integer as it is.

Examples
--------
>>> from nnrls.predictors import KalmanPredictor
>>> pred = KalmanPredictor("cv", q=1e-4, r=1e-4).set_labels({1: "reach", 2: "wave"}, 2)
>>> pred.start("wave"); pred._label
2
>>> import warnings
>>> with warnings.catch_warnings(record=True) as w:
...     warnings.simplefilter("always")
...     pred.start("push"); pred.start("push")
>>> pred._label, len(w)
(2, 1)
>>> print(w[0].message)  # doctest: +NORMALIZE_WHITESPACE
label 'push' is not in the model's label table (1 'reach', 2 'wave'): it runs as the
fallback label 2 'wave'
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = ["UnseenLabelWarning", "check_table", "describe_table", "fallback_of", "resolve_label"]


class UnseenLabelWarning(UserWarning):
    """A label that the model's label table does not hold (run as the fallback)."""


def check_table(labels: Any, fallback: int | None) -> tuple[dict[int, str] | None, int | None]:
    """A validated ``(table, fallback)``: integer labels to names, the fallback in it."""
    if labels is None:
        return None, None
    if not isinstance(labels, Mapping) or not labels:
        raise TypeError("labels must be a non-empty mapping of integer labels to names")
    table: dict[int, str] = {}
    for k, v in labels.items():
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"labels: the keys must be integers, got {k!r}")
        if not isinstance(v, str):
            raise TypeError(f"labels: the names must be strings, got {v!r} for {k}")
        table[int(k)] = v
    names = [v for v in table.values() if v]
    if len(set(names)) != len(names):
        raise ValueError(f"labels: a name appears twice in {table}")
    if fallback is None:
        fallback = min(table)
    if isinstance(fallback, bool) or not isinstance(fallback, (int, np.integer)):
        raise TypeError(f"fallback must be an integer label, got {type(fallback).__name__}")
    if int(fallback) not in table:
        raise ValueError(f"fallback must be a label of the table {sorted(table)}, got {fallback}")
    return dict(sorted(table.items())), int(fallback)


def fallback_of(labels: Iterable[int]) -> int:
    """The label of most trials (the smallest on a tie), from each trial's label.

    >>> fallback_of([2, 1, 2, 3])
    2
    """
    counts = Counter(int(v) for v in labels)
    if not counts:
        raise ValueError("no labels to choose a fallback from")
    return min(counts, key=lambda k: (-counts[k], k))


def _show(table: dict[int, str], k: int) -> str:
    return f"{k} {table[k]!r}" if table[k] else str(k)


def describe_table(table: Mapping[int, str]) -> str:
    """A label table as a user reads it: ``1 'run', 2 'walk'`` (numbers alone where unnamed).

    >>> describe_table({2: "walk", 1: "run", 3: ""})
    "1 'run', 2 'walk', 3"
    """
    ordered = dict(sorted(table.items()))
    return ", ".join(_show(ordered, k) for k in ordered)


#: The largest label magnitude (labels are inputs of the networks).
MAX_LABEL = 10**6


def resolve_label(pred: Any, label: Any) -> int:
    """The integer label `pred` runs `label` as (see the module); warns once if unseen."""
    if isinstance(label, bool) or not isinstance(label, (int, np.integer, str)):
        raise TypeError(f"label must be an integer or a label name, got {type(label).__name__}")
    table: dict[int, str] | None = getattr(pred, "labels", None)
    if table is None:
        if isinstance(label, str):
            raise TypeError(
                f"label must be an integer: this predictor has no label table to look the "
                f"name {label!r} up in (set one with set_labels)"
            )
        if abs(int(label)) > MAX_LABEL:  # the networks take it as an input
            raise ValueError(f"label must be an integer within +-{MAX_LABEL}, got {label}")
        return int(label)
    if isinstance(label, str):
        by_name = {v: k for k, v in table.items() if v}
        if label in by_name:
            return by_name[label]
        text = label.strip()
        number = int(text) if text.lstrip("+-").isdigit() else None
        if number is not None and number in table and not table[number]:
            return number  # "1" (as text, say from a config file) of a table without names
    elif int(label) in table:
        return int(label)
    warned = pred.__dict__.setdefault("_unseen_labels", set())
    fallback = pred.fallback_label if pred.fallback_label is not None else min(table)
    if label not in warned:
        warned.add(label)
        known = describe_table(table)
        digits = isinstance(label, str) and label.strip().lstrip("+-").isdigit()
        hint = (
            f" (the number {int(label)}, not the text, names label {int(label)})" if digits else ""
        )
        warnings.warn(
            f"label {label!r} is not in the model's label table ({known}): it runs as the "
            f"fallback label {_show(table, fallback)}{hint}",
            UnseenLabelWarning,
            stacklevel=3,
        )
    return int(fallback)
