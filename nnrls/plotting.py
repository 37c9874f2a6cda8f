"""Figures like the paper's (the ``plot`` extra: matplotlib), as PNG (200 dpi) and PDF.

* :func:`plot_errors`: forecast error over time at k+1..k+M (each labelled in ms too),
  the paper's RLS-PAA, the recommended method and the identifier, with the class
  boundaries (the paper's Fig. 4),
  on a log scale so that a diverging method does not flatten the others;
* :func:`plot_trajectory`: a test trial with the recommended method's forecasts and 95 %
  ellipsoids (Fig. 2);
* :func:`plot_convergence`: three adapted last-layer parameters of the evaluated
  RLS-PAA (the paper's setting) over the test trials, named by output and feature
  (Fig. 3);
* :func:`plot_calibration`: nominal against observed coverage of the ellipsoids for the
  recommended methods, the paper's RLS-PAA and the baselines, one legend for all;
* :func:`plot_body`: a whole-body test frame (``cmu-body``) with every joint's forecast
  M frames ahead and the shadow of its 95 % ellipsoid, and a close-up of one hand.
"""

from __future__ import annotations

from contextvars import ContextVar
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import check_int
from .evaluation.runner import EvaluationResult
from .gaussian import confidence_ellipsoid
from .predictors import SemiAdaptivePredictor

__all__ = [
    "plot_body",
    "plot_calibration",
    "plot_convergence",
    "plot_errors",
    "plot_trajectory",
    "save_figures",
]


class _Figures:
    """Figures made without pyplot, so the user's backend and pyplot state are untouched."""

    @staticmethod
    def subplots(*args: Any, **kwargs: Any) -> tuple[Any, Any]:
        from matplotlib.figure import Figure

        figsize = kwargs.pop("figsize", None)
        fig = Figure(figsize=figsize)
        return fig, fig.subplots(*args, **kwargs)

    @staticmethod
    def figure(figsize: tuple[float, float] | None = None) -> Any:
        from matplotlib.figure import Figure

        return Figure(figsize=figsize)


def _plt() -> _Figures:
    return _Figures()


#: Figures drawn but not yet saved, while :func:`save_figures` collects them to save in
#: parallel (None: every figure is saved as it is made).
_PENDING: ContextVar[list[tuple[Any, list[Path]]] | None] = ContextVar("_PENDING", default=None)


def _save(fig: Any, out: Path, stem: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.{ext}" for ext in ("png", "pdf")]
    pending = _PENDING.get()
    if pending is None:
        _render(fig, paths)
    else:
        pending.append((fig, paths))
    return paths


def _render(fig: Any, paths: list[Path], rc: dict[str, Any] | None = None) -> None:
    import matplotlib

    with matplotlib.rc_context(rc):  # type: ignore[arg-type]
        for p in paths:
            fig.savefig(p, dpi=200, bbox_inches="tight")


#: colours per method, the same in every figure
COLOURS = {
    "rls-paa": "tab:blue",
    "rls-paa-cv": "tab:green",
    "mix-cv": "tab:olive",
    "identifier": "tab:red",
    "nn-static": "tab:purple",
    "kalman-cv": "tab:orange",
    "const-velocity": "tab:gray",
}


def plot_errors(result: EvaluationResult, dataset: str, out: Path) -> list[Path]:
    """Error norm (cm) per horizon over the concatenated test trials, log scale."""
    plt = _plt()
    methods = [
        m
        for m in ("identifier", "rls-paa", "rls-paa-cv")
        if (dataset, m, "causal") in result.trials
    ]
    if not methods:
        return []
    M = result.trials[(dataset, methods[0], "causal")][0].means.shape[1] // 3
    fig, axes = plt.subplots(M, 1, figsize=(10, 2.3 * M), sharex=True)
    axes = np.atleast_1d(axes)
    for m in methods:
        trials = result.trials[(dataset, m, "causal")]
        E = np.concatenate([t.errors for t in trials]) * 100.0
        for h in range(M):
            err = np.linalg.norm(E[:, 3 * h : 3 * h + 3], axis=1)
            axes[h].plot(np.maximum(err, 1e-3), lw=0.7, color=COLOURS.get(m), label=m)
    trials = result.trials[(dataset, methods[0], "causal")]
    edges = np.cumsum([len(t.times) for t in trials])[:-1]
    labels = [t.label for t in trials]
    tests = result.tests.get(dataset)
    fps = float(tests[0].fps) if tests and tests[0].fps else None  # frames to milliseconds
    for h in range(M):
        for i, e in enumerate(edges):
            style = "-" if labels[i] != labels[i + 1] else ":"
            axes[h].axvline(e, color="k", lw=1.0 if style == "-" else 0.3, ls=style)
        axes[h].set_yscale("log")
        lead = f" ({1000.0 * (h + 1) / fps:.0f} ms)" if fps else ""
        axes[h].set_ylabel(f"k+{h + 1}{lead} error (cm)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=len(methods))
    axes[0].set_title(
        f"{dataset}: forecast error, causal protocol (log scale; solid lines: class "
        "boundaries, dotted: trials)"
    )
    axes[-1].set_xlabel("time step (test trials concatenated)")
    return _save(fig, out, f"errors_{dataset}")


def plot_trajectory(
    result: EvaluationResult, dataset: str, out: Path, every: int = 10
) -> list[Path]:
    """The first test trial with the recommended method's forecasts of p(k+1) and their
    95 % ellipsoids (the paper's RLS-PAA when the recommended method did not run)."""
    plt = _plt()
    method = next(
        (m for m in ("rls-paa-cv", "rls-paa") if (dataset, m, "causal") in result.trials), None
    )
    if method is None or dataset not in result.tests:
        return []
    res = result.trials[(dataset, method, "causal")][0]
    trial = result.tests[dataset][0]
    P = trial.positions * 100.0
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(P[:, 0], P[:, 1], P[:, 2], "k-", lw=1, label="observed trajectory")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 8))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    for n, i in enumerate(range(0, len(res.times), every)):
        e = confidence_ellipsoid(res.means[i], res.covs[i], horizon=1)
        pts = (sphere * e.semi_axes) @ e.rotation.T + e.center
        ax.plot_wireframe(
            *(100.0 * pts[..., j] for j in range(3)), color="tab:blue", lw=0.3,
            label="95% ellipsoid" if n == 0 else None,
        )  # fmt: skip
        ax.scatter(
            *(100.0 * res.means[i, :3]), color="tab:red", s=8,
            label="forecast of p(k+1)" if n == 0 else None,
        )  # fmt: skip
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_zlabel("z (cm)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(
        f"{dataset}, trial {trial.trial_id} ({trial.label_name or f'label {trial.label}'}): "
        f"{method}, every {every}th forecast"
    )
    return _save(fig, out, f"trajectory_{dataset}")


def plot_convergence(result: EvaluationResult, dataset: str, out: Path) -> list[Path]:
    """Three last-layer parameters of the evaluated RLS-PAA (the paper's setting, reset at
    each trial) over the test trials: the output x of p(k+1) on the three features with
    the largest offline weights."""
    from .filters import RLSPAAConfig

    plt = _plt()
    if dataset not in result.networks or dataset not in result.trains:
        return []
    net = result.networks[dataset].rls
    pred = SemiAdaptivePredictor(net, config=RLSPAAConfig.paper()).fit(result.trains[dataset])
    row = net.initial_theta()[0]
    feats = [int(j) for j in np.argsort(-np.abs(row[:-1]))[:3]]
    trace: list[np.ndarray] = []
    starts: list[int] = []
    for tr in result.tests[dataset]:
        starts.append(len(trace))
        pred.start(tr.label)
        for p in tr.positions:
            pred.observe(p)
            trace.append(np.asarray(pred.filters[0].theta)[0, feats].copy())
    T = np.array(trace)
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for j, f in enumerate(feats):
        ax.plot(T[:, j], lw=1, label=f"theta[x of p(k+1), hidden unit {f}]")
    for s0 in starts[1:]:
        ax.axvline(s0, color="k", lw=0.3, ls=":")
    ax.set_xlabel("time step (test trials concatenated; dotted: a new trial, reset)")
    ax.set_ylabel("parameter value")
    ax.legend(fontsize=8)
    ax.set_title(f"{dataset}: three adapted parameters of rls-paa (the paper's setting)")
    return _save(fig, out, f"convergence_{dataset}")


#: the methods of the calibration figure
CALIBRATION_METHODS = ("rls-paa-cv", "mix-cv", "rls-paa", "kalman-cv", "nn-static", "identifier")


def plot_calibration(result: EvaluationResult, out: Path) -> list[Path]:
    """Observed against nominal coverage of the ellipsoids, per data set (causal)."""
    plt = _plt()
    cal = result.calibration
    if cal.empty:
        return []
    cal = cal[(cal.protocol == "causal") & cal.method.isin(CALIBRATION_METHODS)]
    names = list(dict.fromkeys(cal.dataset))
    if not names:
        return []
    fig, axes = plt.subplots(
        1, len(names), figsize=(3.0 * len(names), 3.6), squeeze=False, sharey=True
    )
    handles: dict[str, Any] = {}
    for ax, name in zip(axes[0], names, strict=True):
        sub = cal[cal.dataset == name]
        for method in CALIBRATION_METHODS:
            g = sub[sub.method == method]
            if g.empty:
                continue
            (line,) = ax.plot(g.nominal, g.observed, marker=".", lw=1.0, color=COLOURS.get(method))
            handles[method] = line
        ax.plot([0, 1], [0, 1], "k--", lw=0.8)
        ax.set_title(name)
        ax.set_xlabel("nominal coverage")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
    axes[0][0].set_ylabel("observed coverage (test trials)")
    fig.legend(
        list(handles.values()), list(handles), loc="lower center", ncol=len(handles),
        fontsize=9, bbox_to_anchor=(0.5, -0.16),
    )  # fmt: skip
    fig.suptitle("Calibration of the forecast ellipsoids, causal protocol")
    return _save(fig, out, "calibration")


def save_figures(result: EvaluationResult, out: Path, jobs: int = 1) -> list[Path]:
    """All figures for every evaluated data set, saved by `jobs` processes (rendering a
    figure at 200 dpi and as PDF takes most of its time; the figures are drawn here and
    sent to the processes, which save the same files)."""
    jobs = check_int("jobs", jobs)
    if jobs == 1:  # each figure saved as it is drawn
        return _draw_figures(result, out)
    import matplotlib
    from joblib import Parallel, delayed

    pending: list[tuple[Any, list[Path]]] = []
    token = _PENDING.set(pending)
    try:
        paths = _draw_figures(result, out)
    finally:
        _PENDING.reset(token)
    # the processes save with this process's settings (fonts, PDF font type, ...)
    rc = {k: v for k, v in matplotlib.rcParams.items() if k != "backend"}
    Parallel(n_jobs=min(jobs, max(len(pending), 1)))(
        delayed(_render)(fig, where, rc) for fig, where in pending
    )
    return paths


def _draw_figures(result: EvaluationResult, out: Path) -> list[Path]:
    paths: list[Path] = []
    for name in result.tests:
        paths += plot_errors(result, name, out)
        paths += plot_trajectory(result, name, out)
        paths += plot_convergence(result, name, out)
    paths += plot_calibration(result, out)
    paths += plot_body(result, out)
    paths += plot_body(result.planning, out, lead_ms=500.0)
    for res, tag in ((result, "horizon"), (result.planning, "planning")):
        for (name, method), w in res.weights.items() if res is not None else []:
            paths += plot_weights(w, name, method, out, tag)
    return paths


def plot_weights(
    w: dict[str, Any], dataset: str, method: str, out: Path, tag: str = "horizon"
) -> list[Path]:
    """The aggregation's weights over one test trial: one panel per lead time, one line
    per expert (``weights_<dataset>_<tag>``)."""
    W = np.asarray(w["weights"])
    if W.ndim != 3 or W.shape[0] == 0:
        return []
    L = W.shape[2]
    fig, axes = _plt().subplots(1, L, figsize=(3.2 * L, 3.0), sharey=True, squeeze=False)
    for b, ax in enumerate(axes[0]):
        for i, name in enumerate(w["experts"]):
            ax.plot(w["times"], W[:, i, b], label=name, lw=1.2)
        ax.set_title(f"{w['leads_ms'][b]:g} ms ahead")
        ax.set_xlabel("frame k")
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("weight")
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.suptitle(f"{method} on {dataset}: expert weights over trial {w['trial']}")
    return _save(fig, out, f"weights_{dataset}_{tag}")


#: The joints of each skeleton's close-up panel (the right forearm and hand).
CLOSE_UP = {
    "cmu-body": ("rradius", "rwrist", "rhand", "rfingers", "rthumb"),
    "bandai-body": ("UpperArm_R", "LowerArm_R", "Hand_R"),
}


def plot_body(
    result: EvaluationResult | None,
    out: Path,
    method: str | None = None,
    lead_ms: float | None = None,
) -> list[Path]:
    """A whole-body test frame (``cmu-body`` or ``bandai-body``): the skeleton at time
    k, every joint's forecast of p(k+h) by `method` (``simlpe-rls`` or ``rls-paa-cv``,
    whose forecasts the evaluation keeps; default the first that ran) with the shadow of
    its 95 % ellipsoid (the 2-D marginal at the 3-D level's radius) and the true p(k+h),
    at the lead time nearest `lead_ms` (default the farthest); right, the right forearm
    and hand close up. Files
    ``body_<dataset>`` (``body_<dataset>_<ms>ms`` with `lead_ms`)."""
    from matplotlib.patches import Ellipse

    from .evaluation.body import FIGURE_METHODS
    from .gaussian import chi2_quantile

    if method is not None and method not in FIGURE_METHODS:
        raise ValueError(
            f"method must be one of {list(FIGURE_METHODS)} (the evaluation keeps only their "
            f"forecasts), got {method!r}"
        )
    body = result.body if result is not None else None
    if body is None or body.test is None:
        return []
    if method is None:
        method = next((m for m in FIGURE_METHODS if m in body.forecasts), "")
    if method not in body.forecasts or not body.forecasts[method]:
        return []
    # the first test trial long enough to have forecasts at these lead times
    ok = [j for j, f in enumerate(body.forecasts[method]) if len(f.times)]
    if not ok:
        return []
    res, trial = body.forecasts[method][ok[0]], body.test[ok[0]]
    dataset = body.test.name
    leads = np.asarray(res.leads)
    fps = float(trial.fps)
    b = int(np.argmin(np.abs(1000.0 * leads / fps - lead_ms))) if lead_ms else len(leads) - 1
    h = int(leads[b])
    i = len(res.times) // 2
    k = int(res.times[i])
    J = trial.n_joints
    now = trial.positions[k] * 100.0
    mean = res.means[i].reshape(J, len(leads), 3)[:, b] * 100.0
    true = res.targets[i].reshape(J, len(leads), 3)[:, b] * 100.0
    cov = res.covs[i, :, b] * 1e4
    names = list(trial.joints)
    # the horizontal axis: x or z, whichever the body spreads over more (y is up)
    ax_h = 0 if np.ptp(now[:, 0]) >= np.ptp(now[:, 2]) else 2
    ax_v = 1
    r = float(np.sqrt(chi2_quantile(0.95, 3)))
    # bones between joints that move (a root fixed at the origin is left out)
    still = np.all(trial.positions == 0.0, axis=(0, 2))
    bones = [(a, c) for a, c in body_bones(trial) if not (still[a] or still[c])]
    fig, axes = _plt().subplots(1, 2, figsize=(11, 6))
    hand = [names.index(n) for n in CLOSE_UP.get(dataset, ()) if n in names]
    for ax, idx in zip(axes, (list(range(J)), hand), strict=True):
        for ia, ib in bones:
            ax.plot(now[[ia, ib], ax_h], now[[ia, ib], ax_v], "-", color="0.6", lw=1.5)
            ax.plot(true[[ia, ib], ax_h], true[[ia, ib], ax_v], ":", color="tab:red", lw=0.8)
        for n, j in enumerate(idx):
            C = cov[j][np.ix_([ax_h, ax_v], [ax_h, ax_v])]
            w, V = np.linalg.eigh(C)
            ang = float(np.degrees(np.arctan2(V[1, 1], V[0, 1])))
            ax.add_patch(Ellipse((mean[j, ax_h], mean[j, ax_v]), 2 * r * np.sqrt(w[1]),
                                 2 * r * np.sqrt(w[0]), angle=ang, fill=False,
                                 color="tab:green", lw=1,
                                 label="95% ellipsoid (shadow)" if n == 0 else None))  # fmt: skip
        ax.plot(now[idx, ax_h], now[idx, ax_v], "o", color="k", ms=3, label=f"p(k), k={k}")
        ax.plot(mean[idx, ax_h], mean[idx, ax_v], "o", color="tab:green", ms=3, mfc="none",
                label=f"forecast of p(k+{h})")  # fmt: skip
        ax.plot(true[idx, ax_h], true[idx, ax_v], "x", color="tab:red", ms=4,
                label=f"true p(k+{h})")  # fmt: skip
        if idx and len(idx) < J:  # the close-up: the hand's points and a margin
            pts = np.concatenate([now[idx], mean[idx], true[idx]])
            lo, hi = np.nanmin(pts, axis=0) - 3.0, np.nanmax(pts, axis=0) + 3.0
            ax.set_xlim(lo[ax_h], hi[ax_h])
            ax.set_ylim(lo[ax_v], hi[ax_v])
            ax.set_aspect("equal", adjustable="box")
        else:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{'xyz'[ax_h]} (cm)")
        ax.set_ylabel("y, up (cm)")
    axes[0].set_title(f"all {J} joints")
    axes[1].set_title("right forearm and hand, close up")
    axes[1].legend(loc="best", fontsize=8)
    ms = 1000.0 * h / fps
    fig.suptitle(
        f"{dataset}, trial {trial.trial_id} ({trial.label_name}): {method}, "
        f"forecasts {h} frames ({ms:.0f} ms) ahead"
    )
    return _save(fig, out, f"body_{dataset}" + (f"_{lead_ms:g}ms" if lead_ms else ""))


def body_bones(trial: Any) -> list[tuple[int, int]]:
    """(parent, child) joint index pairs of a whole-body trial's skeleton: the CMU
    skeleton's, or the hierarchy of the trial's BVH file (joints it does not hold, such
    as end sites, are skipped up to the nearest kept ancestor)."""
    names = list(trial.joints)
    if "lhumerus" in names:  # the CMU skeleton
        from .data.body import skeleton_bones

        return [(names.index(a), names.index(b)) for a, b in skeleton_bones()
                if a in names and b in names]  # fmt: skip
    from .data.bvh_text import parse_bvh
    from .data.directory import find_file

    try:
        path = find_file(trial.source)
        joints, _, _ = parse_bvh(path.read_text(errors="replace"), path)
    except (OSError, ValueError, KeyError):  # not a registered BVH file: no bones drawn
        return []
    out = []
    for j in joints:
        if j["name"] not in names:
            continue
        par = j["parent"]
        while par >= 0 and joints[par]["name"] not in names:
            par = joints[par]["parent"]
        if par >= 0:
            out.append((names.index(joints[par]["name"]), names.index(j["name"])))
    return out
