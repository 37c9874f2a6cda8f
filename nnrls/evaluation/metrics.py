r"""Scores of forecasts: MSEE, RMSE, coverage, NLL, ellipsoid volume, step time.

For forecasts :math:`\hat x` with covariance :math:`\Sigma` of targets x (3L values,
the positions at L lead times), over all scored times; "horizon" h names the lead time
in frames (1..M for the paper's horizon):

* ``msee_cm2``: mean squared error in cm^2, overall (horizon "all", axis "all"), per
  horizon h (the 3 values of p(k+h)) and per axis;
* ``rmse_cm``: its square root;
* ``coverage95``: share of targets p(k+h) inside the 95 % ellipsoid of block h
  (:math:`\chi^2_3(0.95)`), per horizon and pooled;
* ``nll``: mean negative log-likelihood of the 3 values of block h under
  :math:`\mathcal N(\hat x_h, \Sigma_h)` (nats), per horizon; pooled over horizons for
  "all";
* ``volume_cm3``: mean volume of the 95 % ellipsoids, per horizon;
* ``step_us``: median wall time of one step (observe + forecast), microseconds.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..gaussian import chi2_quantile, ellipsoid_volume, log_pdf_batch
from ..predictors import TrialResult

__all__ = [
    "METRICS",
    "block_stats",
    "calibration_scales",
    "coverage_curve",
    "score_trials",
    "usable",
]

METRICS = ("msee_cm2", "rmse_cm", "coverage95", "nll", "volume_cm3", "step_us")
AXES = ("x", "y", "z")


def block_stats(
    errors: FloatArray, covs: FloatArray, horizon: int, level: float = 0.95
) -> dict[str, Any]:
    """Per-row Mahalanobis distance, log-density and ellipsoid volume of block `horizon`
    (1-based: the block of the first lead time is 1)."""
    sl = slice(3 * horizon - 3, 3 * horizon)
    e = errors[:, sl]
    C = covs[:, sl, sl]
    dens = log_pdf_batch(e, C)
    q = chi2_quantile(level, 3)
    volume = ellipsoid_volume(C, level)
    return {"maha2": dens.maha2, "nll": -dens.log_pdf, "volume": volume, "inside": dens.maha2 <= q}


def _mean(x: FloatArray) -> float:
    """Mean over the entries that exist (NaN: a missing target frame)."""
    finite = np.isfinite(x)
    if finite.all():
        return float(np.mean(x))
    return float(np.mean(x[finite])) if finite.any() else float("nan")


def usable(results: Sequence[TrialResult]) -> list[TrialResult]:
    """The results with at least one forecast (a trial shorter than N + M + 1 frames has none)."""
    return [r for r in results if len(r) > 0]


def score_trials(
    results: Sequence[TrialResult], horizon: int | None = None
) -> list[dict[str, Any]]:
    """Tidy rows ``{horizon, axis, metric, value}`` for a method's trial results; the
    horizon of a row is its lead time in frames (the results' ``leads``; `horizon` is not
    used and kept for old callers).

    Trials without a forecast (shorter than N + M + 1 frames) are skipped; if none is
    left, ValueError. Missing target frames (NaN) are left out of every metric: each is
    computed on the targets that exist.
    """
    rows: list[dict[str, Any]] = []
    if not results:
        return rows
    kept = usable(results)
    if not kept:
        raise ValueError(
            f"no forecasts to score: none of the {len(results)} trials has a forecast (each "
            "is shorter than N + M + 1 frames, or its frames are missing)"
        )
    if len(kept) < len(results):
        warnings.warn(
            f"{len(results) - len(kept)} of {len(results)} trials have no forecast to "
            "score (too short, or missing frames) and were skipped",
            UserWarning,
            stacklevel=2,
        )
    E = np.concatenate([r.errors for r in kept]) * 100.0  # cm
    C = np.concatenate([r.covs for r in kept])
    steps = np.concatenate([r.step_seconds for r in kept])

    def add(h: int | str, axis: str, metric: str, value: float) -> None:
        rows.append({"horizon": h, "axis": axis, "metric": metric, "value": float(value)})

    sq = E**2
    overall = _mean(sq)
    add("all", "all", "msee_cm2", overall)
    add("all", "all", "rmse_cm", np.sqrt(overall))
    for a, name in enumerate(AXES):
        v = _mean(sq[:, a::3])
        add("all", name, "msee_cm2", v)
        add("all", name, "rmse_cm", np.sqrt(v))
    inside, nll, vol = [], [], []
    for b, h in enumerate(kept[0].leads, start=1):
        block = sq[:, 3 * b - 3 : 3 * b]
        ok = np.isfinite(block).all(axis=1)
        v = _mean(block)
        add(h, "all", "msee_cm2", v)
        add(h, "all", "rmse_cm", np.sqrt(v))
        for a, name in enumerate(AXES):
            add(h, name, "msee_cm2", _mean(block[:, a]))
        Eh, Ch = (E, C) if ok.all() else (E[ok], C[ok])
        st = block_stats(Eh / 100.0, Ch, b)
        inside.append(st["inside"])
        nll.append(st["nll"])
        vol.append(st["volume"] * 1e6)  # m^3 -> cm^3
        add(h, "all", "coverage95", _mean(st["inside"].astype(float)))
        add(h, "all", "nll", _mean(st["nll"]))
        add(h, "all", "volume_cm3", _mean(st["volume"] * 1e6))
    add("all", "all", "coverage95", _mean(np.concatenate(inside).astype(float)))
    add("all", "all", "nll", _mean(np.concatenate(nll)))
    add("all", "all", "volume_cm3", _mean(np.concatenate(vol)))
    add("all", "all", "step_us", float(np.median(steps) * 1e6))
    return rows


def coverage_curve(
    results: Sequence[TrialResult], horizon: int | None, levels: Sequence[float]
) -> FloatArray:
    """Observed coverage of the nominal `levels`, pooled over lead times (calibration;
    `horizon` is not used: the results' lead times are)."""
    kept = usable(results)
    E = np.concatenate([r.errors for r in kept])
    C = np.concatenate([r.covs for r in kept])
    parts = []
    for h in range(1, len(kept[0].leads) + 1):
        ok = np.isfinite(E[:, 3 * h - 3 : 3 * h]).all(axis=1)
        parts.append(block_stats(E[ok], C[ok], h)["maha2"])
    maha = np.concatenate(parts)
    return np.array([float(np.mean(maha <= chi2_quantile(lv, 3))) for lv in levels])


def _maha2(results: Sequence[TrialResult], horizon: int) -> FloatArray:
    """Squared Mahalanobis distances (rows, M) of the complete rows."""
    out = []
    for r in results:
        keep = r.valid if r.valid is not None else np.ones(len(r), dtype=bool)
        if not keep.any():
            continue
        e = r.errors[keep]
        C = r.covs[keep]
        cols = []
        for h in range(horizon):
            sl = slice(3 * h, 3 * h + 3)
            cols.append(log_pdf_batch(e[:, sl], C[:, sl, sl]).maha2)
        out.append(np.column_stack(cols))
    return np.concatenate(out) if out else np.zeros((0, horizon))


def calibration_scales(results: Sequence[TrialResult], horizon: int) -> FloatArray:
    r"""Per-horizon covariance scales: the 95th percentile of :math:`d^2` over
    :math:`\chi^2_3(0.95)` (1 where there are no rows)."""
    d2 = _maha2(results, horizon)
    if d2.shape[0] == 0:
        return np.ones(horizon)
    q = np.quantile(d2, 0.95, axis=0)
    out: FloatArray = np.clip(q / chi2_quantile(0.95, 3), 1e-6, 1e6)
    return out
