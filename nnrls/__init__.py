"""nnrls: online human motion prediction with semi-adaptable neural networks.

A network trained offline gives features; its last layer is adapted online by
recursive least squares with forgetting (RLS-PAA), and the mean squared estimation
error (MSEE) of every forecast is propagated (Cheng, Zhao, Liu and Tomizuka).
"""

from .filters import (
    Ellipsoid,
    LinearRLSPAAFilter,
    RLSPAABatchResult,
    RLSPAAFilter,
    confidence_ellipsoid,
    horizon_block,
)

__version__ = "0.1.0"

__all__ = [
    "Ellipsoid",
    "LinearRLSPAAFilter",
    "RLSPAABatchResult",
    "RLSPAAFilter",
    "__version__",
    "confidence_ellipsoid",
    "horizon_block",
]
