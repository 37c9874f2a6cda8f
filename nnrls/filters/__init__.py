"""Filter objects in filterpy's style (numpy and scipy only; no torch).

RLS-PAA with its MSEE (:class:`RLSPAAFilter` for the paper's Kronecker model,
:class:`LinearRLSPAAFilter` for any measurement matrix, :class:`RLSPAABank` for many
filters stepped together, :class:`MEKFFilter` for several layers of a network (MEKF),
:class:`BaseRLSPAAFilter` for
any measurement model object), its options (:class:`RLSPAAConfig`), its measurement
models (:mod:`nnrls.filters.models`), the MSEE representations
(:mod:`nnrls.filters.msee`) and the pure step functions (:mod:`nnrls.filters.state`,
:mod:`nnrls.filters.kernels`). Motion predictors built on them are in
:mod:`nnrls.predictors`.
"""

from .bank import RLSPAABank
from .base import BaseRLSPAAFilter
from .batch import RLSPAABatchResult
from .config import RLSPAAConfig
from .errors import FilterDivergenceError, FilterResetWarning
from .identifier import IdentifierFilter, IdentifierSettings, IdentifierState
from .mekf import MEKFFilter
from .models import KroneckerModel, LinearModel, MeasurementModel
from .msee import CentralMSEE, DenseMSEE, FactoredMSEE
from .rls_paa import LinearRLSPAAFilter, RLSPAAFilter
from .state import RLSPAAState

__all__ = [
    "BaseRLSPAAFilter",
    "CentralMSEE",
    "DenseMSEE",
    "FactoredMSEE",
    "FilterDivergenceError",
    "FilterResetWarning",
    "IdentifierFilter",
    "IdentifierSettings",
    "IdentifierState",
    "KroneckerModel",
    "LinearModel",
    "LinearRLSPAAFilter",
    "MEKFFilter",
    "MeasurementModel",
    "RLSPAABank",
    "RLSPAABatchResult",
    "RLSPAAConfig",
    "RLSPAAFilter",
    "RLSPAAState",
]
