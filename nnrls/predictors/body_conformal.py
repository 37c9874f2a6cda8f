r"""Online calibration of whole-body ellipsoids: adaptive conformal inference per joint.

The whole-body counterpart of :class:`~nnrls.predictors.ConformalPredictor`: a
:class:`BodyConformalPredictor` wraps any :class:`~nnrls.predictors.body.BodyPredictor`,
keeps its means, and scales the 3 x 3 covariance of each joint j and lead time l by a
factor :math:`c_{jl}` that adaptive conformal inference (Gibbs and Candès, NeurIPS 2021)
sets from the squared Mahalanobis radii of the joint's earlier forecasts at that lead,
one :class:`~nnrls.predictors.conformal.ConformalCalibrator` "lead" per (joint, lead).
When :math:`p_j(k)` is observed, the forecast of it made at :math:`k - h_l` is scored
under its raw block (the base's covariance), with the scale that was in force when it
was issued. Per joint, because joints differ (a wrist moves more than a hip, and a
style never seen can move one more than the training data did): offline scales from
training folds cannot know that; the online ones learn it within a trial and keep it
across trials (``reset="keep"``, the default).
"""

from __future__ import annotations

import copy
from typing import ClassVar, Literal

import numpy as np

from .._validation import FloatArray, check_choice
from .body import BodyPredictor
from .conformal import ConformalCalibrator, squared_radii

__all__ = ["BodyConformalPredictor"]


class BodyConformalPredictor(BodyPredictor):
    """A whole-body predictor whose ellipsoids are calibrated online, per joint and lead.

    Parameters
    ----------
    base : BodyPredictor
        Copied: the wrapper owns it (fit it first).
    level : float, default 0.95
        Target coverage of each joint's ellipsoid at each lead time.
    gamma : float, default 0.005
        Step size of adaptive conformal inference, per joint and lead.
    window : int or None, default 1000
        Scores per joint and lead the quantile is taken over.
    reset : {"keep", "trial"}, default "keep"
        Keep the calibration across trials, or restart it at each trial.

    Examples
    --------
    >>> from nnrls.predictors.body_kinematic import BodyConstantVelocity
    >>> rng = np.random.default_rng(0)
    >>> P = np.cumsum(rng.normal(0, 0.01, (600, 4, 3)), axis=0)
    >>> cv = BodyConstantVelocity(horizon=2, cov=1e-6 * np.eye(6))  # too small: calibrated
    >>> cp = BodyConformalPredictor(cv, gamma=0.02)
    >>> res = cp.run_trial(P)
    >>> cover = cp.calibrator.coverage
    >>> bool(abs(cover.mean() - 0.95) < 0.02), res.covs.shape[1:]
    (True, (4, 2, 3, 3))
    """

    _choices: ClassVar[dict[str, tuple[str, ...]]] = {"reset": ("keep", "trial")}

    def __init__(
        self,
        base: BodyPredictor,
        *,
        level: float = 0.95,
        gamma: float = 0.005,
        window: int | None = 1000,
        reset: Literal["keep", "trial"] = "keep",
    ) -> None:
        if not isinstance(base, BodyPredictor):
            raise TypeError(f"base must be a BodyPredictor, got {type(base).__name__}")
        super().__init__(n_past=base.n_past, horizon=base.leads)
        self.base = copy.deepcopy(base)
        self.reset = check_choice("reset", reset, self._choices["reset"])
        ConformalCalibrator(1, level=level, gamma=gamma, window=window)  # options checked
        self._options = {"level": level, "gamma": gamma, "window": window}
        self.calibrator: ConformalCalibrator | None = None
        self.name = base.name
        self.min_history = base.min_history
        self.imputes = base.imputes
        self._issued: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}

    def _start(self, label: int, n_joints: int) -> None:
        L = self.n_leads
        cal = self.calibrator
        if cal is None or cal.n_leads != n_joints * L or self.reset == "trial":
            self.calibrator = ConformalCalibrator(n_joints * L, **self._options)  # type: ignore[arg-type]
        self.base._start(label, n_joints)
        self._issued = {}

    def _observe(self, k: int, P: FloatArray, seen: np.ndarray) -> None:
        self.base._observe(k, P, seen)
        cal = self.calibrator
        if cal is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        L = self.n_leads
        rows: list[int] = []
        scores: list[float] = []
        issued: list[float] = []
        for li, h in enumerate(self.leads):
            got = self._issued.get(k - h)
            if got is None:
                continue
            mean, blocks, scale = got
            e = P[k] - mean[:, 3 * li : 3 * li + 3]  # (J, 3)
            ok = seen[k] & np.isfinite(e).all(axis=1) & np.isfinite(blocks[:, li]).all(axis=(1, 2))
            j = np.flatnonzero(ok)
            if not j.size:
                continue
            d2 = squared_radii(e[j], blocks[j, li])
            rows += (j * L + li).tolist()
            scores += d2.tolist()
            issued += scale[j, li].tolist()
        if rows:
            cal._update(rows, scores, issued)
        self._issued.pop(k - self.horizon, None)  # nothing older is scored again

    def _forecast(self, k: int, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        mean, blocks = self.base._forecast(k, P)
        cal = self.calibrator
        if cal is None:  # pragma: no cover - set by _start
            raise ValueError("call run_trial")
        scale = cal.scales.reshape(-1, self.n_leads).copy()  # (J, L)
        self._issued[k] = (mean, blocks, scale)
        return mean, blocks * scale[:, :, None, None]
