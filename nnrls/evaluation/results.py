"""What an evaluation produces: the tidy tables' columns, :class:`EvaluationResult`
and the wide MSEE table (the results of :func:`~nnrls.evaluation.evaluate`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from ..data import TrajectorySet, list_datasets
from ..predictors import TrialResult
from .body import BodyRun
from .methods import METHODS, Networks
from .selection import Selection

__all__ = [
    "CALIBRATION_LEVELS",
    "COLUMNS",
    "FILE_COLUMNS",
    "PLANNING_DATASETS",
    "PLANNING_METHODS",
    "PLANNING_MS",
    "DatasetInfo",
    "EvaluationResult",
    "msee_table",
]

CALIBRATION_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)
COLUMNS = ["seed", "dataset", "method", "protocol", "horizon", "axis", "metric", "value",
           "lead_ms", "lead_set", "lead_asked_ms"]  # fmt: skip
#: The columns of ``results.csv``: the single-joint rows have joint ``all``.
FILE_COLUMNS = [*COLUMNS[:6], "joint", *COLUMNS[6:]]
#: The planning lead times of the default study (milliseconds) and its data sets.
PLANNING_MS = (100.0, 250.0, 500.0, 1000.0)
PLANNING_DATASETS = ("kinect", "cmu", "bandai", "bandai-body", "cmu-body")
#: The methods of the planning table (the recommended ones and every baseline that runs
#: at sparse lead times).
PLANNING_METHODS = ("mix-cv", "rls-paa-cv", "nn-static", "rls-linear", "kalman-cv",
                    "kalman-ca", "particle-cv", "const-velocity", "zero-velocity")  # fmt: skip


@dataclass
class DatasetInfo:
    """What was evaluated for one data set."""

    name: str
    train_trials: int
    test_trials: int
    test_frames: int
    networks_cached: bool
    seconds_networks: float


@dataclass
class EvaluationResult:
    """Everything :func:`evaluate` produced.

    ``results`` is the tidy table (``seed, dataset, method, protocol, horizon, axis,
    metric, value``); ``per_trial`` the squared-error sums per trial and horizon that the
    bootstrap intervals need (:mod:`nnrls.evaluation.stats`); ``timings`` the seconds of
    every task, by stage. The other fields keep the first seed's objects for the figures.
    """

    results: pd.DataFrame
    calibration: pd.DataFrame
    trials: dict[tuple[str, str, str], list[TrialResult]] = field(default_factory=dict)
    tests: dict[str, TrajectorySet] = field(default_factory=dict)
    networks: dict[str, Networks] = field(default_factory=dict)
    trains: dict[str, TrajectorySet] = field(default_factory=dict)
    info: dict[str, DatasetInfo] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    quick: bool = False
    seconds: float = 0.0
    seeds: tuple[int, ...] = (0,)
    per_trial: pd.DataFrame = field(default_factory=pd.DataFrame)
    timings: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: (seed, data set) -> the cross-validated selection
    selections: dict[tuple[int, str], Selection] = field(default_factory=dict)
    #: the whole-body stage (``cmu-body``), or None when it did not run
    body: BodyRun | None = None
    #: the study at the planning lead times (``planning_ms``), or None
    planning: EvaluationResult | None = None
    #: whether the run made its networks and selections (not from the cache), by data set
    #: (the cost book's keys: :func:`~nnrls.evaluation.estimate.record`)
    cold: dict[Any, bool] = field(default_factory=dict)
    #: the aggregation's regret against each expert (:func:`regret_rows`, per data set)
    regret: list[dict[str, Any]] = field(default_factory=list)
    #: (data set, method) -> the aggregation's weights over the last test trial
    weights: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)

    def regret_table(self) -> pd.DataFrame:
        """The regret rows of this study and its planning study (``regret.csv``)."""
        rows = [{"lead_set": "horizon", **r} for r in self.regret]
        if self.planning is not None:
            rows += [{"lead_set": "planning", **r} for r in self.planning.regret]
        cols = ["lead_set", "seed", "dataset", "method", "expert", "horizon", "lead_ms",
                "rounds", "regret_cm2", "regret_per_round_cm2"]  # fmt: skip
        return pd.DataFrame(rows, columns=cols)

    def body_results(self) -> pd.DataFrame:
        """The whole-body rows (columns of ``results.csv``; empty without them)."""
        if self.body is None:
            return pd.DataFrame(columns=FILE_COLUMNS)
        df = pd.DataFrame(self.body.rows, columns=FILE_COLUMNS)
        df["horizon"] = df["horizon"].astype(str)
        return df

    def file_results(self) -> pd.DataFrame:
        """Every row, with the ``joint`` column (the contents of ``results.csv``), the
        planning study's rows included."""
        one = self.results.assign(joint="all")[FILE_COLUMNS]
        parts = [one, self.body_results()]
        if self.planning is not None:
            parts.append(self.planning.file_results())
        parts = [p for p in parts if len(p)]
        return pd.concat(parts, ignore_index=True) if len(parts) > 1 else one

    def selection_table(self) -> pd.DataFrame:
        """Every selection's rows (``seed, dataset, candidate, fold, metric, value,
        chosen``): the contents of ``selection.csv``."""
        rows = [{"seed": s, **r} for (s, _), sel in self.selections.items() for r in sel.rows]
        rows += self.body.selection_rows if self.body is not None else []
        cols = ["seed", "dataset", "candidate", "fold", "metric", "value", "chosen"]
        return pd.DataFrame(rows, columns=cols)


def msee_table(results: pd.DataFrame, protocol: str = "causal") -> pd.DataFrame:
    """MSEE (cm^2), rows data sets, columns methods, for one protocol (mean over seeds)."""
    sel = results[
        (results.metric == "msee_cm2")
        & (results.horizon == "all")
        & (results.axis == "all")
        & (results.protocol == protocol)
    ]
    table = sel.pivot_table(index="dataset", columns="method", values="value", aggfunc="mean")
    order = [m for m in METHODS if m in table.columns]
    rows = [d for d in list_datasets() if d in table.index]
    rows += [d for d in dict.fromkeys(sel.dataset) if d not in rows]  # users' data sets
    return table.loc[rows, order]
