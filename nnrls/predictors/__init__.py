"""Online motion predictors behind one interface (:class:`Predictor`).

Each predictor forecasts the next M positions of a joint with a mean and a 3M x 3M
covariance from the positions observed so far in a trial. The semi-adaptable network
(:class:`SemiAdaptivePredictor`) is built on :class:`~nnrls.filters.RLSPAAFilter`; the
baselines are the identifier-based algorithm, Kalman and particle filters on the
kinematic models of :mod:`nnrls.predictors.kinematics`, the network without adaptation
and constant-velocity extrapolation; :class:`MixturePredictor` mixes any of them by
their predictive likelihoods; :class:`MEKFPredictor` and :class:`OnlineGradientPredictor`
adapt more than the last layer; :mod:`nnrls.predictors.body` forecasts whole bodies.
:meth:`Predictor.run_trial` runs the protocols. Only what a user constructs, calls or
reads back is exported here; the helpers stay in their modules.
"""

from .aggregation import AggregatePredictor, Regret
from .base import PROTOCOLS, Predictor, Protocol
from .conformal import ConformalCalibrator, ConformalPredictor
from .identifier import IdentifierPredictor
from .kalman import KalmanPredictor
from .mixture import MixturePredictor
from .online_nn import MEKFPredictor, OnlineGradientPredictor
from .particle import ParticlePredictor
from .persist import load_predictor
from .result import TrialResult
from .semi_adaptive import AdaptiveLinearPredictor, SemiAdaptivePredictor
from .static import ConstantVelocityPredictor, StaticNetworkPredictor, ZeroVelocityPredictor

__all__ = [
    "PROTOCOLS",
    "AdaptiveLinearPredictor",
    "AggregatePredictor",
    "ConformalCalibrator",
    "ConformalPredictor",
    "ConstantVelocityPredictor",
    "IdentifierPredictor",
    "KalmanPredictor",
    "MEKFPredictor",
    "MixturePredictor",
    "OnlineGradientPredictor",
    "ParticlePredictor",
    "Predictor",
    "Protocol",
    "Regret",
    "SemiAdaptivePredictor",
    "StaticNetworkPredictor",
    "TrialResult",
    "ZeroVelocityPredictor",
    "load_predictor",
]
