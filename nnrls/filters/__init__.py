"""Online estimators and predictors (numpy and scipy only; no torch)."""

from .ellipsoid import Ellipsoid, confidence_ellipsoid, horizon_block
from .identifier import IdentifierPredictor, IdentifierSettings, identifier_targets
from .kalman import KalmanPredictor
from .particle import ParticlePredictor
from .predictor import PROTOCOLS, Predictor, TrialResult
from .rls_paa import LinearRLSPAAFilter, RLSPAABatchResult, RLSPAAFilter
from .semi_adaptive import AdaptiveLinearPredictor, SemiAdaptivePredictor
from .static import ConstantVelocityPredictor, StaticNetworkPredictor

__all__ = [
    "PROTOCOLS",
    "AdaptiveLinearPredictor",
    "ConstantVelocityPredictor",
    "Ellipsoid",
    "IdentifierPredictor",
    "IdentifierSettings",
    "KalmanPredictor",
    "LinearRLSPAAFilter",
    "ParticlePredictor",
    "Predictor",
    "RLSPAABatchResult",
    "RLSPAAFilter",
    "SemiAdaptivePredictor",
    "StaticNetworkPredictor",
    "TrialResult",
    "confidence_ellipsoid",
    "horizon_block",
    "identifier_targets",
]
