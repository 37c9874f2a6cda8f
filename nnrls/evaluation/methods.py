"""The methods the evaluation compares, built and fitted for one data set.

Every method is fitted on the training trials only (networks, noise levels, the
cross-validated selection of :mod:`.selection`); the test trials are touched only when
scoring. Each method
is one :class:`Method` entry of :data:`METHODS` (its name, description, builder and
flags), the one place where the set of methods is written.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..data import TrajectorySet, make_windows, prepare
from ..data.windows import Leads, lead_frames
from ..features import MLPFeatureMap
from ..filters import RLSPAAConfig
from ..filters.rls_paa_kernel import available as compiled_available
from ..predictors import (
    AdaptiveLinearPredictor,
    AggregatePredictor,
    ConformalPredictor,
    ConstantVelocityPredictor,
    IdentifierPredictor,
    KalmanPredictor,
    ParticlePredictor,
    Predictor,
    SemiAdaptivePredictor,
    StaticNetworkPredictor,
    ZeroVelocityPredictor,
)
from ..predictors.identifier import identifier_network
from ..training import PAPER_CONFIG, TrainConfig, train_cached
from .agg_selection import WARM_FRAMES, baseline_experts, build_aggregate
from .online_selection import LAYERS, online_predictor
from .selection import ACI_STEP, Selection, selected_network_predictor

__all__ = [
    "ADAPTIVE_NETWORKS",
    "BASELINES",
    "KEEP_TRIALS",
    "METHODS",
    "RECOMMENDED",
    "RECOMMENDED_METHOD",
    "SHARED_FITS",
    "Method",
    "Networks",
    "build_method",
    "fit_kalman",
    "prepare",
    "train_networks",
]

ID_DELTA = 0.03
#: The RLS-PAA backend of the evaluation: compiled when numba is installed (the results
#: agree with the numpy reference to 1e-12), numpy otherwise.
BACKEND = "compiled" if compiled_available() else "numpy"


@dataclass
class Networks:
    """The offline networks of one data set.

    The identifier uses the RLS network's own weights (as the authors did), so one
    network per data set is trained.
    """

    rls: MLPFeatureMap
    cached: bool
    #: the selection's candidates trained on all training trials (name -> network)
    candidates: dict[str, MLPFeatureMap] = field(default_factory=dict)


def train_networks(
    name: str,
    train: TrajectorySet,
    *,
    epochs: int | None = None,
    seed: int = 0,
    progress: bool = False,
    threads: int | None = None,
    n_past: int = 3,
    horizon: Leads = 3,
) -> Networks:
    """Train (or load from the cache) the paper's network for a data set, for history N
    and horizon M or lead times (torch is imported only to train; `threads`: torch's
    threads while training)."""
    w = make_windows(train, n_past, horizon, smooth=False)
    cfg = TrainConfig(
        seed=seed,
        progress=progress,
        epochs=epochs or PAPER_CONFIG.epochs,
        n_past=n_past,
        leads=lead_frames(horizon),
    )
    rls, cached = train_cached(
        w.S, w.X, cfg, name=f"{name}-rls", meta={"dataset": name}, threads=threads
    )
    return Networks(rls, cached)


def fit_kalman(
    train: TrajectorySet, model: str, quick: bool, n_past: int = 3, horizon: Leads = 3
) -> KalmanPredictor:
    """A Kalman filter with its noise fitted on the training trials (shared by methods)."""
    frames = 300 if quick else 1500
    pred = KalmanPredictor(model, n_past=n_past, horizon=horizon)  # type: ignore[arg-type]
    return pred.fit(train, max_frames=frames)


#: The shared fits a data set needs: name -> function of (train, quick, N, M).
SHARED_FITS: dict[str, Callable[[TrajectorySet, bool, int, Any], Any]] = {
    "kalman-cv": lambda train, quick, N, M: fit_kalman(train, "cv", quick, N, M),
    "kalman-ca": lambda train, quick, N, M: fit_kalman(train, "ca", quick, N, M),
}


@dataclass(frozen=True)
class Setting:
    """What a builder may use: the networks, the training trials and the run's options.

    `fits` holds what several methods share, fitted once per data set
    (:data:`SHARED_FITS`): the constant-velocity Kalman filter serves ``kalman-cv`` and
    both particle filters.
    """

    nets: Networks
    train: TrajectorySet
    seed: int
    quick: bool
    fits: dict[str, Any] = field(default_factory=dict)
    #: the cross-validated selection of the data set (:mod:`.selection`)
    selection: Selection | None = None

    def selected(self) -> Selection:
        """The selection, or a clear error when the run made none."""
        if self.selection is None:
            raise ValueError("the -cv methods need the selection (evaluate makes it)")
        return self.selection

    def selected_network(self) -> MLPFeatureMap:
        """The network of the selected candidate, trained on all training trials."""
        sel = self.selected()
        net = self.nets.candidates.get(sel.candidate)
        if net is None:
            raise ValueError(f"the network of candidate {sel.candidate!r} is missing")
        return net

    def rls_cv(self) -> SemiAdaptivePredictor:
        """The cross-validated semi-adaptable network, calibrated offline (the folds'
        95th percentile of the held-out Mahalanobis distances)."""
        sel = self.selected()
        net = self.selected_network()
        pred = selected_network_predictor(net, sel.adaptation, self.train, backend=BACKEND)
        pred.calibrate(sel.scales)
        return pred

    def experts(self) -> list[Predictor]:
        """The aggregation's experts: the selected semi-adaptable network, the same
        network without adaptation, both Kalman filters, constant velocity, and
        :func:`~nnrls.evaluation.agg_selection.baseline_experts` (the paper's network
        without adaptation, RLS-PAA on the raw input)."""
        static = StaticNetworkPredictor(self.selected_network(), name="nn-static-cv")
        static = static.fit(self.train)
        cv = ConstantVelocityPredictor(n_past=self.n_past, horizon=self.horizon).fit(self.train)
        more = baseline_experts(self.nets.rls, self.selected().candidate, self.train,
                                self.n_past, self.horizon)  # fmt: skip
        return [self.rls_cv(), static, self.kalman("cv"), self.kalman("ca"), cv, *more]

    def aggregate(self) -> AggregatePredictor:
        """The aggregation of :meth:`experts` with the setting the folds chose (rule and
        reset; :func:`~nnrls.evaluation.selection.build_aggregate`: with kept weights,
        warmed up on training trials). The regret report covers the test trials only."""
        warm = WARM_FRAMES // 3 if self.quick else WARM_FRAMES
        return build_aggregate(self.experts, self.train, self.selected().aggregation, warm)

    def online(self, kind: str, adapt: int | str) -> Predictor:
        """The MEKF, SGD or Adam row on the paper's network, with the selected setting."""
        params = self.selected().online.get(kind)
        if params is None:
            raise ValueError(f"the selection has no setting for {kind!r}")
        return online_predictor(kind, self.nets.rls, params, self.train, adapt)

    def kalman(self, model: str) -> KalmanPredictor:
        """A fitted Kalman filter of `model` ("cv" or "ca"): the shared fit, copied."""
        key = f"kalman-{model}"
        fitted = self.fits.get(key)
        if fitted is None:
            fitted = SHARED_FITS[key](self.train, self.quick, self.n_past, self.horizon)
        return copy.deepcopy(fitted)  # type: ignore[no-any-return]

    @property
    def n_past(self) -> int:
        """History N of the run (the networks')."""
        return self.nets.rls.n_past

    @property
    def horizon(self) -> tuple[int, ...]:
        """The lead times of the run (the networks'; 1..M for a horizon M)."""
        return self.nets.rls.leads

    @property
    def frames(self) -> int:
        """Training frames for the Kalman noise fits."""
        return 300 if self.quick else 1500

    @property
    def particles(self) -> int:
        """Particles of the particle filters."""
        return 200 if self.quick else 1000


@dataclass(frozen=True)
class Method:
    """One compared method."""

    name: str
    description: str
    build: Callable[[Setting], Predictor]
    #: an adaptive network: also run under the paper's protocols (apriori, aposteriori)
    adaptive_network: bool = False
    #: keep its trial results for the figures
    keep_trials: bool = False
    #: a baseline that the recommended methods are compared with (paired bootstrap)
    baseline: bool = False
    #: a recommended method (chosen by cross-validation on training trials)
    recommended: bool = False
    #: whether it runs with history N and horizon M (the identifier steps whole windows)
    #: (N and the lead times in frames; the paper's horizon M is 1..M)
    supports: Callable[[int, tuple[int, ...]], bool] = lambda N, leads: True
    #: its settings come from the data set's selection (cross-validated)
    selected: bool = False
    #: run when no methods are named (False: only on request, e.g. ``--methods``)
    default: bool = True


_LIST = [
    Method(
        "rls-paa",
        "semi-adaptable network, the paper's exact RLS-PAA (joint; F0 1000, lam1 0.998, "
        "plain forgetting)",
        lambda s: SemiAdaptivePredictor(
            s.nets.rls, config=RLSPAAConfig.paper(backend=BACKEND)
        ).fit(s.train),
        adaptive_network=True,
        keep_trials=True,
    ),
    Method(
        "rls-paa-ph",
        "semi-adaptable network, one RLS-PAA gain per horizon (causal)",
        lambda s: SemiAdaptivePredictor(s.nets.rls, mode="per_horizon", backend=BACKEND).fit(
            s.train
        ),
        adaptive_network=True,
    ),
    Method(
        "rls-paa-cv",
        "semi-adaptable network, parameterization, gain, forgetting, reset and calibration "
        "chosen by cross-validation grouped by person, style or take on training trials; "
        "95 % ellipsoids calibrated online (adaptive conformal inference); the network half "
        "of mix-cv",
        lambda s: ConformalPredictor(s.rls_cv(), level=0.95, gamma=ACI_STEP),
        adaptive_network=True,
        keep_trials=True,
        recommended=True,
    ),
    Method(
        "mix-cv",
        "online aggregation (BOA or ML-Poly, per lead time) of rls-paa-cv, its network "
        "without adaptation, kalman-cv, kalman-ca, const-velocity, nn-static and "
        "rls-linear, with a regret bound against the best of them, its weights carried "
        "from trial to trial or per label; 95 % ellipsoids calibrated online (adaptive "
        "conformal inference)",
        lambda s: ConformalPredictor(s.aggregate(), level=0.95, gamma=ACI_STEP),
        keep_trials=True,
        recommended=True,
    ),
    Method(
        "mekf-last",
        "MEKF on the network's last layer only (what adapting a second layer adds); "
        "gain and forgetting cross-validated",
        lambda s: s.online("mekf-last", 1),
        selected=True,
    ),
    Method(
        "mekf",
        f"MEKF (EKF with forgetting, node-decoupled) on the network's last {LAYERS} "
        "layers; gain and forgetting cross-validated",
        lambda s: s.online("mekf", LAYERS),
        selected=True,
    ),
    Method(
        "mekf-all",
        "MEKF on every layer of the network (on request: slow); the mekf row's settings",
        lambda s: s.online("mekf", "all"),
        selected=True,
        default=False,
    ),
    Method(
        "sgd",
        f"online SGD on the network's last {LAYERS} layers; learning rate cross-validated",
        lambda s: s.online("sgd", LAYERS),
        selected=True,
    ),
    Method(
        "adam",
        f"online Adam on the network's last {LAYERS} layers; learning rate cross-validated",
        lambda s: s.online("adam", LAYERS),
        selected=True,
    ),
    Method(
        "identifier",
        "identifier-based adaptation (Ravichandar and Dani) as the authors ran it, causal",
        lambda s: IdentifierPredictor(s.nets.rls).fit(s.train),
        keep_trials=True,
        baseline=True,
        supports=lambda N, leads: leads == tuple(range(1, N + 1)),
    ),
    Method(
        "identifier-shared-v",
        "the identifier with one RISE integral v shared by the interleaved passes (unstable)",
        lambda s: IdentifierPredictor(s.nets.rls, shared_v=True).fit(s.train),
        supports=lambda N, leads: leads == tuple(range(1, N + 1)),
    ),
    Method(
        "nn-static",
        "the RLS network without adaptation (paper: NN w/o, RLS net)",
        lambda s: StaticNetworkPredictor(s.nets.rls).fit(s.train),
        baseline=True,
    ),
    Method(
        "nn-static-id",
        "the identifier's network, one Euler step, no adaptation (paper: NN w/o, ID net)",
        lambda s: StaticNetworkPredictor(
            identifier_network(s.nets.rls), derivative_step=ID_DELTA
        ).fit(s.train),
        supports=lambda N, leads: leads == tuple(range(1, N + 1)),
    ),
    Method(
        "rls-linear",
        "RLS-PAA on the raw input, no network",
        lambda s: AdaptiveLinearPredictor(
            n_past=s.n_past, horizon=s.horizon, F0=1.0, backend=BACKEND
        ).fit(s.train),
        baseline=True,
    ),
    Method(
        "kalman-cv",
        "Kalman filter, constant velocity (noise fitted by likelihood)",
        lambda s: s.kalman("cv"),
        baseline=True,
    ),
    Method(
        "kalman-ca",
        "Kalman filter, constant acceleration (noise fitted by likelihood)",
        lambda s: s.kalman("ca"),
        baseline=True,
    ),
    Method(
        "particle-cv",
        "particle filter, constant velocity, 1000 particles",
        lambda s: ParticlePredictor(
            n_past=s.n_past, horizon=s.horizon, n_particles=s.particles, seed=s.seed
        ).fit(s.train, kalman=s.kalman("cv")),
        baseline=True,
    ),
    Method(
        "particle-nn",
        "particle filter, the network as transition, 1000 particles",
        lambda s: ParticlePredictor(
            motion="network", feature_map=s.nets.rls, n_particles=s.particles, seed=s.seed
        ).fit(s.train, kalman=s.kalman("cv")),
        baseline=True,
        supports=lambda N, leads: leads == tuple(range(1, leads[-1] + 1)),
    ),
    Method(
        "const-velocity",
        "extrapolation at the last velocity",
        lambda s: ConstantVelocityPredictor(n_past=s.n_past, horizon=s.horizon).fit(s.train),
        baseline=True,
    ),
    Method(
        "zero-velocity",
        "the last observed position repeated (Martinez, Black and Romero, CVPR 2017)",
        lambda s: ZeroVelocityPredictor(n_past=s.n_past, horizon=s.horizon).fit(s.train),
        baseline=True,
    ),
]
#: method name -> :class:`Method` (the order of the tables).
METHODS: dict[str, Method] = {m.name: m for m in _LIST}
#: Methods that adapt a network online: the ones run under the paper's protocols too.
ADAPTIVE_NETWORKS = tuple(m.name for m in _LIST if m.adaptive_network)
#: Methods whose trial results are kept for the figures.
KEEP_TRIALS = tuple(m.name for m in _LIST if m.keep_trials)
#: The baselines of the paired comparisons.
BASELINES = tuple(m.name for m in _LIST if m.baseline)
#: The one method we recommend (``nnrls train``'s default, named so in the docs).
RECOMMENDED_METHOD = "mix-cv"
#: The methods reported as ours (they need the data set's :class:`~.selection.Selection`).
RECOMMENDED = tuple(m.name for m in _LIST if m.recommended)
#: Every method that needs the selection.
SELECTED = tuple(m.name for m in _LIST if m.recommended or m.selected)
#: The methods that need the selection's MEKF, SGD and Adam settings (made only for them).
ONLINE_SELECTED = tuple(m.name for m in _LIST if m.selected and not m.recommended)
#: The methods run when none are named.
DEFAULT_METHODS = tuple(m.name for m in _LIST if m.default)


def build_method(
    method: str,
    nets: Networks,
    train: TrajectorySet,
    seed: int = 0,
    quick: bool = False,
    fits: dict[str, Any] | None = None,
    selection: Selection | None = None,
) -> Predictor:
    """A fitted predictor of `method` for a data set (`quick`: cheaper fits).

    `fits` are the data set's shared fits (:data:`SHARED_FITS`), made here if missing;
    `selection` the data set's cross-validated selection (for the ``-cv`` methods).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {list(METHODS)}")
    setting = Setting(nets, train, seed, quick, dict(fits or {}), selection)
    pred = METHODS[method].build(setting)
    pred.name = method
    return pred
