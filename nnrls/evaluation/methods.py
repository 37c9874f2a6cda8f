"""The methods the evaluation compares, built and fitted for one data set.

Every method is fitted on the training trials only (networks, noise levels, the
tuned variant's settings); the test trials are touched only when scoring.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data.trajectory import Trajectory, TrajectorySet
from ..data.windows import make_windows, smooth_positions
from ..features import MLPFeatureMap
from ..filters import (
    AdaptiveLinearPredictor,
    ConstantVelocityPredictor,
    IdentifierPredictor,
    KalmanPredictor,
    ParticlePredictor,
    Predictor,
    SemiAdaptivePredictor,
    StaticNetworkPredictor,
    identifier_targets,
)
from ..training import PAPER_CONFIG, TrainConfig, train_cached

__all__ = ["ADAPTIVE_NETWORKS", "METHODS", "Networks", "build_method", "prepare", "train_networks"]

#: method name -> description (the order of the tables).
METHODS: dict[str, str] = {
    "rls-paa": "semi-adaptable network, the paper's RLS-PAA (joint; F0 1000, lam1 0.998)",
    "rls-paa-ph": "semi-adaptable network, one RLS-PAA gain per horizon (causal)",
    "rls-paa-prior": "semi-adaptable network, F0 from the training features, state kept",
    "rls-paa-tuned": "semi-adaptable network, F0/lam1/reset chosen on training trials",
    "identifier": "identifier-based adaptation (Ravichandar and Dani), the authors' gains",
    "nn-static": "the RLS network without adaptation (paper: NN w/o, RLS net)",
    "nn-static-id": "the identifier's network without adaptation (paper: NN w/o, ID net)",
    "rls-linear": "RLS-PAA on the raw input, no network",
    "kalman-cv": "Kalman filter, constant velocity (noise fitted by likelihood)",
    "kalman-ca": "Kalman filter, constant acceleration (noise fitted by likelihood)",
    "particle-cv": "particle filter, constant velocity, 1000 particles",
    "particle-nn": "particle filter, the network as transition, 1000 particles",
    "const-velocity": "extrapolation at the last velocity",
}
#: Methods that adapt a network online: the ones run under the paper's protocols too.
ADAPTIVE_NETWORKS = ("rls-paa", "rls-paa-ph", "rls-paa-prior", "rls-paa-tuned")
ID_DELTA = 0.03


def prepare(ts: TrajectorySet) -> TrajectorySet:
    """Apply the paper's smoothing where the data set calls for it (raw CMU takes)."""
    out = []
    for tr in ts:
        if tr.meta.get("smooth") and not tr.smoothed:
            tr = Trajectory(
                smooth_positions(tr.positions),
                tr.label,
                tr.trial_id,
                fps=tr.fps,
                timestamps=tr.timestamps,
                label_name=tr.label_name,
                subject=tr.subject,
                joint=tr.joint,
                source=tr.source,
                smoothed=True,
                meta=dict(tr.meta),
            )
        out.append(tr)
    return TrajectorySet(out, ts.name)


@dataclass
class Networks:
    """The offline networks of one data set."""

    rls: MLPFeatureMap
    identifier: MLPFeatureMap
    cached: bool


def train_networks(
    name: str,
    train: TrajectorySet,
    *,
    epochs: int | None = None,
    seed: int = 0,
    progress: bool = False,
) -> Networks:
    """Train (or load from the cache) the paper's network and the identifier's network."""
    w = make_windows(train, smooth=False)
    cfg = TrainConfig(seed=seed, progress=progress, epochs=epochs or PAPER_CONFIG.epochs)
    id_cfg = TrainConfig(
        hidden=(40,),
        activation="sigmoid",
        seed=seed,
        progress=progress,
        epochs=epochs or PAPER_CONFIG.epochs,
    )
    rls, c1 = train_cached(w.S, w.X, cfg, name=f"{name}-rls", meta={"dataset": name})
    ident, c2 = train_cached(
        w.S,
        identifier_targets(w.S, w.X, delta=ID_DELTA),
        id_cfg,
        name=f"{name}-id",
        meta={"dataset": name},
    )
    return Networks(rls, ident, c1 and c2)


def _score(pred: Predictor, trials: TrajectorySet) -> float:
    errs = [pred.run_trial(tr.positions, tr.label).errors for tr in trials]
    return float(np.mean(np.concatenate(errs) ** 2))


def tune_semi_adaptive(
    net: MLPFeatureMap, train: TrajectorySet, max_trials: int = 10
) -> dict[str, Any]:
    """Pick F0, lam1 and reset by causal MSE on (at most `max_trials`) training trials."""
    val = train[-max_trials:]
    best: tuple[float, dict[str, Any]] | None = None
    for F0 in (1000.0, 10.0, 1.0, 0.1):
        for lam1 in (0.998, 0.99):
            for reset in ("trial", "keep"):
                kw = {"F0": F0, "lam1": lam1, "reset": reset}
                pred = SemiAdaptivePredictor(net, **kw).fit(train)  # type: ignore[arg-type]
                mse = _score(pred, val)
                if best is None or mse < best[0]:
                    best = (mse, kw)
    if best is None:  # pragma: no cover - the grid is not empty
        raise RuntimeError("empty grid")
    return best[1]


def build_method(
    method: str, nets: Networks, train: TrajectorySet, seed: int = 0, quick: bool = False
) -> Predictor:
    """A fitted predictor of `method` for a data set (`quick`: cheaper fits)."""
    frames = 300 if quick else 1500
    particles = 200 if quick else 1000
    builders: dict[str, Callable[[], Predictor]] = {
        "rls-paa": lambda: SemiAdaptivePredictor(nets.rls).fit(train),
        "rls-paa-ph": lambda: SemiAdaptivePredictor(
            nets.rls, mode="per_horizon", name="rls-paa-ph"
        ).fit(train),
        "rls-paa-prior": lambda: SemiAdaptivePredictor(
            nets.rls, F0="prior", reset="keep", name="rls-paa-prior"
        ).fit(train),
        "rls-paa-tuned": lambda: SemiAdaptivePredictor(
            nets.rls,
            name="rls-paa-tuned",
            **tune_semi_adaptive(nets.rls, train, max_trials=3 if quick else 10),
        ).fit(train),
        "identifier": lambda: IdentifierPredictor(nets.identifier).fit(train),
        "nn-static": lambda: StaticNetworkPredictor(nets.rls).fit(train),
        "nn-static-id": lambda: StaticNetworkPredictor(
            nets.identifier, derivative_step=ID_DELTA, name="nn-static-id"
        ).fit(train),
        "rls-linear": lambda: AdaptiveLinearPredictor(F0=1.0).fit(train),
        "kalman-cv": lambda: KalmanPredictor("cv").fit(train, max_frames=frames),
        "kalman-ca": lambda: KalmanPredictor("ca").fit(train, max_frames=frames),
        "particle-cv": lambda: ParticlePredictor(n_particles=particles, seed=seed).fit(
            train, max_frames=frames
        ),
        "particle-nn": lambda: ParticlePredictor(
            motion="network", feature_map=nets.rls, n_particles=particles, seed=seed
        ).fit(train, max_frames=frames),
        "const-velocity": lambda: ConstantVelocityPredictor().fit(train),
    }
    if method not in builders:
        raise ValueError(f"unknown method {method!r}; choose from {list(METHODS)}")
    pred = builders[method]()
    pred.name = method
    return pred
