"""The forecasts of one trial (:class:`TrialResult`, what
:meth:`~nnrls.predictors.Predictor.run_trial` returns)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray

__all__ = ["TrialResult"]


@dataclass(frozen=True)
class TrialResult:
    """Forecasts of one trial, one row per scored time k (read-only arrays).

    Attributes
    ----------
    times : numpy.ndarray of int, shape (K,)
        The time index k of each forecast (0-based within the trial).
    means : numpy.ndarray, shape (K, 3L)
    covs : numpy.ndarray, shape (K, 3L, 3L)
    targets : numpy.ndarray, shape (K, 3L)
        The true positions at the lead times; NaN where a target frame is missing.
    step_seconds : numpy.ndarray, shape (K,)
        Wall time of observe + forecast (+ adapt) at each k.
    label : int
    protocol : str
    valid : numpy.ndarray of bool, shape (K,)
        Whether the step had complete data: its window of N positions and its targets
        were all observed (False where a forecast was made across a dropout).
    leads : tuple of int
        The lead times of the forecast blocks, in frames (1..M for a horizon).
    """

    times: np.ndarray
    means: FloatArray
    covs: FloatArray
    targets: FloatArray
    step_seconds: FloatArray
    label: int
    protocol: str
    valid: np.ndarray | None = None
    leads: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.leads:
            object.__setattr__(self, "leads", tuple(range(1, self.means.shape[-1] // 3 + 1)))

    @property
    def errors(self) -> FloatArray:
        """``targets - means`` (NaN where a target frame is missing)."""
        out: FloatArray = self.targets - self.means
        return out

    def __len__(self) -> int:
        return int(self.times.shape[0])


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
