r"""Confidence ellipsoids of Gaussian forecasts.

The region of level :math:`\alpha` of :math:`\mathcal N(\mu, \Sigma)` in d dimensions is

.. math::

    \{x : (x-\mu)^T \Sigma^{-1} (x-\mu) \le \chi^2_d(\alpha)\},

an ellipsoid with semi-axes :math:`\sqrt{\chi^2_d(\alpha)\,\lambda_i}` along the
eigenvectors of :math:`\Sigma`. For a forecast of M positions with covariance
:math:`X_{xx}` (3M x 3M), horizon h uses the 3 x 3 block h.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from .._validation import FloatArray, as_covariance, as_finite_array, check_int, check_range

__all__ = ["Ellipsoid", "confidence_ellipsoid", "horizon_block"]


@dataclass(frozen=True)
class Ellipsoid:
    """A confidence ellipsoid: ``center + rotation @ diag(semi_axes) @ unit sphere``.

    Attributes
    ----------
    center : numpy.ndarray, shape (d,)
    semi_axes : numpy.ndarray, shape (d,)
        Lengths, in increasing order.
    rotation : numpy.ndarray, shape (d, d)
        Orthonormal columns: the axis directions.
    level : float
        Probability content under the Gaussian.
    """

    center: FloatArray
    semi_axes: FloatArray
    rotation: FloatArray
    level: float

    @property
    def volume(self) -> float:
        """Volume of the ellipsoid (in the units of the data, cubed for d = 3)."""
        d = self.center.shape[0]
        from math import gamma, pi

        return float(pi ** (d / 2) / gamma(d / 2 + 1) * np.prod(self.semi_axes))

    def contains(self, point: Any) -> bool:
        """Whether `point` lies inside (or on) the ellipsoid."""
        q = as_finite_array("point", point, self.center.shape)
        local = self.rotation.T @ (q - self.center)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(
                self.semi_axes > 0, local / self.semi_axes, np.where(local == 0, 0, np.inf)
            )
        return bool(np.sum(r**2) <= 1.0 + 1e-12)


def horizon_block(
    mean: Any, cov: Any, horizon: int, dim: int = 3
) -> tuple[FloatArray, FloatArray]:
    """Mean and covariance of horizon `horizon` (1-based) of a stacked forecast.

    Examples
    --------
    >>> m, c = horizon_block(np.arange(6.0), np.eye(6), horizon=2)
    >>> m
    array([3., 4., 5.])
    """
    mu = np.asarray(mean, dtype=float)
    if mu.ndim != 1 or mu.shape[0] % dim:
        raise ValueError(f"mean must have shape (dim * M,) with dim = {dim}, got {mu.shape}")
    M = mu.shape[0] // dim
    h = check_int("horizon", horizon)
    if h > M:
        raise ValueError(f"horizon must be in 1..{M}, got {h}")
    S = as_covariance("cov", cov, mu.shape[0])
    sl = slice((h - 1) * dim, h * dim)
    return mu[sl].copy(), S[sl, sl].copy()


def confidence_ellipsoid(
    mean: Any, cov: Any, *, horizon: int | None = None, level: float = 0.95, dim: int = 3
) -> Ellipsoid:
    r"""The `level` confidence ellipsoid of a Gaussian, optionally of one horizon block.

    Parameters
    ----------
    mean, cov : array_like
        Mean (d,) and covariance (d, d); with `horizon`, a stacked forecast (dim M,) and
        its (dim M, dim M) covariance, of which block `horizon` (1-based) is used.
    horizon : int, optional
        Which position of the forecast.
    level : float, default 0.95
        Probability content, in (0, 1).
    dim : int, default 3
        Dimension of one position.

    Examples
    --------
    >>> e = confidence_ellipsoid(np.zeros(3), np.eye(3))
    >>> round(float(e.semi_axes[0]) ** 2, 4)  # the chi-square(3) 0.95 quantile
    7.8147
    >>> e.contains([1.0, 1.0, 1.0]), e.contains([3.0, 0.0, 0.0])
    (True, False)
    """
    lv = check_range("level", level, 0.0, 1.0, low_open=True, high_open=True)
    if horizon is not None:
        mu, S = horizon_block(mean, cov, horizon, dim)
    else:
        mu = np.asarray(mean, dtype=float).copy()
        if mu.ndim != 1:
            raise ValueError(f"mean must be a vector, got shape {mu.shape}")
        S = as_covariance("cov", cov, mu.shape[0])
    vals, vecs = np.linalg.eigh(S)
    vals = np.clip(vals, 0.0, None)
    q = float(chi2.ppf(lv, mu.shape[0]))
    return Ellipsoid(mu, np.sqrt(q * vals), vecs, lv)
