"""Online estimators (numpy and scipy only; no torch)."""

from .ellipsoid import Ellipsoid, confidence_ellipsoid, horizon_block
from .rls_paa import LinearRLSPAAFilter, RLSPAABatchResult, RLSPAAFilter

__all__ = [
    "Ellipsoid",
    "LinearRLSPAAFilter",
    "RLSPAABatchResult",
    "RLSPAAFilter",
    "confidence_ellipsoid",
    "horizon_block",
]
