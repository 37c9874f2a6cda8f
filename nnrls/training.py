"""Offline training of the networks (PyTorch, the ``train`` extra) and their export.

The paper's network: input 3N + 2, two ReLU hidden layers of 40, a linear output of 3M,
L2 loss, Adam with learning rate 1e-3, 100 epochs, batches of 50 (the identifier
baseline uses this network's own weights). :func:`train` returns a
:class:`TrainedModel` whose :attr:`~TrainedModel.feature_map` is a numpy
:class:`~nnrls.features.MLPFeatureMap`, so that filtering never imports torch.

Extensions, off in the paper configuration: standardised inputs and outputs
(``normalize``), inputs relative to the last position (``inputs``) and targets offset
from the last position or from constant-velocity extrapolation (``targets``; see
:mod:`nnrls.parameterization`). All are folded into the exported feature map's theta
and offset.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from ._validation import FloatArray, check_int, check_range
from .data.directory import cache_dir, code_hash
from .data.windows import lead_frames
from .features import MLPFeatureMap
from .parameterization import (
    Inputs,
    Targets,
    check_parameterization,
    target_offset,
    transform_inputs,
)

try:
    __version__ = version("nnrls")
except PackageNotFoundError:  # pragma: no cover - an uninstalled source tree
    __version__ = "0+unknown"

__all__ = [
    "PAPER_CONFIG",
    "TrainConfig",
    "TrainedModel",
    "build_torch_model",
    "cache_path",
    "train",
    "train_cached",
]


@dataclass(frozen=True)
class TrainConfig:
    """Training configuration; the defaults are the paper's."""

    hidden: tuple[int, ...] = (40, 40)
    activation: Literal["relu", "sigmoid", "tanh"] = "relu"
    epochs: int = 100
    batch_size: int = 50
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0
    validation_fraction: float = 0.0
    normalize: bool = False
    inputs: Inputs = "absolute"
    targets: Targets = "absolute"
    n_past: int = 3
    progress: bool = True
    #: the lead times of the targets in frames (None: 1..M, the paper's horizon)
    leads: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        check_int("n_past", self.n_past)
        if self.leads is not None:
            object.__setattr__(self, "leads", lead_frames(list(self.leads)))
        check_parameterization(self.n_past, self.inputs, self.targets)
        check_int("epochs", self.epochs)
        check_int("batch_size", self.batch_size)
        check_range("lr", self.lr, 0.0, np.inf, low_open=True, high_open=True)
        check_range("validation_fraction", self.validation_fraction, 0.0, 1.0, high_open=True)
        for h in self.hidden:
            check_int("hidden", h)

    def key(self) -> dict[str, Any]:
        """The fields that change the result (``progress`` does not)."""
        d = asdict(self)
        d.pop("progress")
        d["hidden"] = list(self.hidden)
        if self.leads is None or self.leads == tuple(range(1, len(self.leads) + 1)):
            d.pop("leads")  # 1..M: the paper's horizon, keyed as before lead times existed
        else:
            d["leads"] = list(self.leads)
        return d


PAPER_CONFIG = TrainConfig()


@dataclass
class TrainedModel:
    """The result of :func:`train`."""

    feature_map: MLPFeatureMap
    config: TrainConfig
    loss_history: list[float]
    val_history: list[float] = field(default_factory=list)
    train_seconds: float = 0.0


def build_torch_model(n_inputs: int, n_outputs: int, config: TrainConfig) -> Any:
    """The torch ``nn.Sequential`` of a configuration."""
    import torch
    from torch import nn

    act = {"relu": nn.ReLU, "sigmoid": nn.Sigmoid, "tanh": nn.Tanh}[config.activation]
    layers: list[Any] = []
    prev = n_inputs
    for width in config.hidden:
        layers += [nn.Linear(prev, width), act()]
        prev = width
    layers.append(nn.Linear(prev, n_outputs))
    return nn.Sequential(*layers).to(torch.float64)


def _layers(model: Any) -> list[tuple[Any, Any]]:
    """The (weight, bias) of each linear layer of `model`, input to output."""
    return [(m.weight, m.bias) for m in model if hasattr(m, "weight")]


def _loss_and_grads(
    layers: list[tuple[Any, Any]], activation: str, x: Any, y: Any
) -> tuple[Any, list[Any]]:
    """The mean squared error of the network on the batch ``x -> y`` and its gradient
    with respect to ``[W1, b1, W2, b2, ...]``, by back-propagation written out.

    These are the calls autograd makes for ``mse_loss(model(x), y).backward()``, one
    for one (a linear layer is ``addmm(b, x, W.t())``; its gradients are ``g.t() @ x``
    for W, ``g.sum(0)`` for b and ``g @ W`` for its input, then the activation's
    backward), so the numbers are the same, bitwise (``test_training`` checks it
    against autograd); without autograd's graph, which costs more than the arithmetic
    in a network this small. Call under ``torch.no_grad()``.
    """
    import torch

    aten = torch.ops.aten
    act = {"relu": torch.relu, "sigmoid": torch.sigmoid, "tanh": torch.tanh}[activation]
    outs = [x]
    for w, b in layers[:-1]:
        outs.append(act(torch.addmm(b, outs[-1], w.t())))  # h_i = act(h_{i-1} W_i^T + b_i)
    w, b = layers[-1]
    pred = torch.addmm(b, outs[-1], w.t())  # the linear output layer
    loss = torch.nn.functional.mse_loss(pred, y)
    g = aten.mse_loss_backward(torch.ones((), dtype=pred.dtype), pred, y, 1)  # 1: "mean"
    grads: list[Any] = []
    for i in range(len(layers) - 1, -1, -1):
        grads[:0] = [g.t().mm(outs[i]), g.sum(0)]  # dL/dW_i, dL/db_i
        if i:  # dL/dh_{i-1}, through the activation (nothing for the input itself)
            g = g.mm(layers[i][0])
            if activation == "relu":
                g = aten.threshold_backward(g, outs[i], 0)
            else:
                g = getattr(aten, f"{activation}_backward")(g, outs[i])
    return loss, grads


class _Adam:
    """``torch.optim.Adam(params, lr, weight_decay=..., foreach=True).step()``: the
    same foreach calls in the same order (so the same numbers, bitwise; ``test_training``
    checks it against torch's optimizer), without the optimizer's per-step bookkeeping,
    for gradients given rather than read from ``p.grad``. Call under ``torch.no_grad()``.
    """

    def __init__(self, params: list[Any], lr: float, weight_decay: float) -> None:
        import torch

        self.params, self.lr, self.weight_decay = params, lr, weight_decay
        self.beta1, self.beta2, self.eps = 0.9, 0.999, 1e-8  # torch's defaults
        self.m = [torch.zeros_like(p) for p in params]  # first moments
        self.v = [torch.zeros_like(p) for p in params]  # second moments
        self.t = 0

    def step(self, grads: list[Any]) -> None:
        import torch

        self.t += 1
        if self.weight_decay != 0:
            grads = list(torch._foreach_add(grads, self.params, alpha=self.weight_decay))
        torch._foreach_lerp_(self.m, grads, 1 - self.beta1)  # m = b1 m + (1 - b1) g
        torch._foreach_mul_(self.v, self.beta2)  # v = b2 v + (1 - b2) g^2
        torch._foreach_addcmul_(self.v, grads, grads, 1 - self.beta2)
        bias1 = 1 - self.beta1 ** float(self.t)
        bias2 = 1 - self.beta2 ** float(self.t)
        denom = torch._foreach_sqrt(self.v)  # sqrt(v / bias2) + eps
        torch._foreach_div_(denom, bias2**0.5)
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(self.params, self.m, denom, (self.lr / bias1) * -1)


def _export(
    model: Any, config: TrainConfig, norm: dict[str, FloatArray | None], meta: dict[str, Any]
) -> MLPFeatureMap:
    linears = [m for m in model if hasattr(m, "weight")]
    arrays = [
        (m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy())
        for m in linears
    ]
    return MLPFeatureMap(
        arrays[:-1],
        arrays[-1],
        config.activation,
        input_mean=norm["in_mean"],
        input_scale=norm["in_scale"],
        output_mean=norm["out_mean"],
        output_scale=norm["out_scale"],
        inputs=config.inputs,
        targets=config.targets,
        n_past=config.n_past,
        meta=meta,
        lead_times=config.leads,
    )


def train(
    S: Any,
    X: Any,
    config: TrainConfig = PAPER_CONFIG,
    *,
    meta: dict[str, Any] | None = None,
    threads: int | None = None,
) -> TrainedModel:
    """Train a network on windows ``S`` (rows, 3N+2) -> ``X`` (rows, 3M), seeded.

    `threads`, if given, is torch's number of threads while training (then restored);
    it changes the speed, not the result.

    Deterministic on the CPU for a given seed (torch's deterministic algorithms, a
    seeded shuffle). Interrupting (Ctrl-C) raises KeyboardInterrupt after the current
    batch, leaving nothing half-written.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> S = np.column_stack([rng.normal(size=(200, 2)), np.ones(200)])
    >>> X = S[:, :1] - S[:, 1:2]
    >>> cfg = TrainConfig(hidden=(8,), epochs=20, progress=False)
    >>> model = train(S, X, cfg)
    >>> model.loss_history[-1] < model.loss_history[0]
    True
    """
    import torch

    S = np.asarray(S, dtype=float)
    X = np.asarray(X, dtype=float)
    if S.ndim != 2 or X.ndim != 2 or S.shape[0] != X.shape[0]:
        raise ValueError(
            f"S and X must be (rows, n_in) and (rows, n_out), got {S.shape}, {X.shape}"
        )
    if not (np.isfinite(S).all() and np.isfinite(X).all()):
        raise ValueError("S and X must be finite")
    # seeded and deterministic, leaving torch's global state as it was found
    deterministic = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    n_threads = torch.get_num_threads()
    try:
        torch.use_deterministic_algorithms(True)
        if threads is not None:
            torch.set_num_threads(threads)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            return _train(S, X, config, meta)
    finally:
        torch.use_deterministic_algorithms(deterministic, warn_only=warn_only)
        torch.set_num_threads(n_threads)


def _least_squares(model: Any, S: FloatArray, Y: FloatArray, ridge: float) -> None:
    """Set a single linear layer to the (ridge) least-squares fit of Y on S."""
    import torch

    A = np.column_stack([S, np.ones(S.shape[0])])
    G = A.T @ A + max(ridge, 1e-10) * A.shape[0] * np.eye(A.shape[1])
    coef = np.linalg.solve(G, A.T @ Y)
    (lin,) = [m for m in model if hasattr(m, "weight")]
    with torch.no_grad():
        lin.weight.copy_(torch.from_numpy(coef[:-1].T.copy()))
        lin.bias.copy_(torch.from_numpy(coef[-1].copy()))


def _train(
    S: FloatArray, X: FloatArray, config: TrainConfig, meta: dict[str, Any] | None
) -> TrainedModel:
    import torch

    rng = np.random.default_rng(config.seed)
    n_raw = S.shape[1]
    if config.leads is not None and 3 * len(config.leads) != X.shape[1]:
        raise ValueError(
            f"config.leads {list(config.leads)} need targets X of {3 * len(config.leads)} "
            f"columns, got {X.shape[1]}"
        )
    Y = X - target_offset(S, config.n_past, X.shape[1], config.targets, config.leads)
    S = transform_inputs(S, config.n_past, config.inputs)
    norm: dict[str, FloatArray | None] = dict.fromkeys(
        ("in_mean", "in_scale", "out_mean", "out_scale")
    )
    Sn, Yn = S, Y
    if config.normalize:
        sd = S.std(axis=0)
        in_mean, in_scale = S.mean(axis=0), np.where(sd > 0, sd, 1.0)
        out_mean = Y.mean(axis=0)
        out_scale = np.where(Y.std(axis=0) > 0, Y.std(axis=0), 1.0)
        norm.update(in_mean=in_mean, in_scale=in_scale, out_mean=out_mean, out_scale=out_scale)
        Sn = (S - in_mean) / in_scale
        Yn = (Y - out_mean) / out_scale
    order = rng.permutation(S.shape[0])
    n_val = round(config.validation_fraction * S.shape[0])
    val_idx, tr_idx = order[:n_val], order[n_val:]
    St = torch.from_numpy(Sn[tr_idx])
    Yt = torch.from_numpy(Yn[tr_idx])
    Sv = torch.from_numpy(Sn[val_idx])
    Yv = torch.from_numpy(Yn[val_idx])
    model = build_torch_model(S.shape[1], X.shape[1], config)
    # Adam and back-propagation written out (the same numbers as torch.optim.Adam and
    # autograd, bitwise; a third of the time in a network this small)
    layers = _layers(model)
    opt = _Adam([p for wb in layers for p in wb], config.lr, config.weight_decay)
    loss_fn = torch.nn.MSELoss()
    gen = torch.Generator().manual_seed(config.seed)
    losses: list[float] = []
    vals: list[float] = []
    t0 = time.perf_counter()
    if not config.hidden:
        # no hidden layer: the least-squares fit is the loss's exact minimum
        _least_squares(model, Sn[tr_idx], Yn[tr_idx], config.weight_decay)
        with torch.no_grad():
            losses.append(float(loss_fn(model(St), Yt)))
            if n_val:
                vals.append(float(loss_fn(model(Sv), Yv)))
    epochs = range(config.epochs if config.hidden else 0)
    bar = tqdm(epochs, desc="train", unit="epoch", disable=not config.progress)
    for _ in bar:
        perm = torch.randperm(St.shape[0], generator=gen)
        total = 0.0
        with torch.no_grad():
            # the epoch's rows in shuffled order once; a batch is a slice of them
            S_ep, Y_ep = St.index_select(0, perm), Yt.index_select(0, perm)
            for start in range(0, St.shape[0], config.batch_size):
                x = S_ep[start : start + config.batch_size]
                loss, grads = _loss_and_grads(
                    layers, config.activation, x, Y_ep[start : start + config.batch_size]
                )
                opt.step(grads)
                total += float(loss) * x.shape[0]
            losses.append(total / St.shape[0])
            if n_val:
                vals.append(float(loss_fn(model(Sv), Yv)))
        bar.set_postfix(loss=f"{losses[-1]:.3g}")
    seconds = time.perf_counter() - t0
    info = {
        "architecture": {
            "hidden": list(config.hidden),
            "activation": config.activation,
            "n_inputs": n_raw,
            "n_outputs": X.shape[1],
            "n_past": config.n_past,
            "horizon": X.shape[1] // 3 if config.leads is None else config.leads[-1],
            "leads": list(config.leads or range(1, X.shape[1] // 3 + 1)),
        },
        "training": config.key(),
        "final_loss": losses[-1],
        "train_seconds": seconds,
        "rows": int(S.shape[0]),
        "nnrls_version": __version__,
        **(meta or {}),
    }
    return TrainedModel(_export(model, config, norm, info), config, losses, vals, seconds)


def _data_hash(S: FloatArray, X: FloatArray) -> str:
    h = hashlib.sha256()
    for a in (S, X):
        arr = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def cache_path(
    S: Any, X: Any, config: TrainConfig, *, name: str = "model", cache: Path | None = None
) -> Path:
    """Where :func:`train_cached` keeps the network of these windows and configuration
    (whether or not it is there yet)."""
    S = np.asarray(S, dtype=float)
    X = np.asarray(X, dtype=float)
    key = hashlib.sha256(
        json.dumps(
            {
                "config": config.key(),
                "data": _data_hash(S, X),
                "v": __version__,
                "code": code_hash(),
            },
            sort_keys=True,
        ).encode()
    ).hexdigest()[:20]
    folder = cache if cache is not None else cache_dir() / "models"
    return folder / f"{name}-{key}.npz"


def train_cached(
    S: Any,
    X: Any,
    config: TrainConfig = PAPER_CONFIG,
    *,
    name: str = "model",
    cache: Path | None = None,
    meta: dict[str, Any] | None = None,
    threads: int | None = None,
) -> tuple[MLPFeatureMap, bool]:
    """Train once per (configuration, data, version); later calls load the saved file.

    Returns ``(feature_map, loaded_from_cache)``. Files live in
    ``cache_dir()/models`` (``$NNRLS_CACHE``), keyed by a SHA-256 of the configuration,
    the windows, the package version and the training code (:func:`code_hash`).
    """
    S = np.asarray(S, dtype=float)
    X = np.asarray(X, dtype=float)
    path = cache_path(S, X, config, name=name, cache=cache)
    folder, key = path.parent, path.stem.rsplit("-", 1)[-1]
    if path.is_file():
        try:
            return MLPFeatureMap.load(path), True
        except ValueError as exc:
            warnings.warn(
                f"the cached model {path} is unreadable ({exc}); it was removed and the "
                "network is trained again",
                RuntimeWarning,
                stacklevel=2,
            )
            path.unlink(missing_ok=True)
    model = train(
        S, X, config, meta={"name": name, "cache_key": key, **(meta or {})}, threads=threads
    )
    tmp = folder / f".{name}-{key}.{os.getpid()}.tmp.npz"
    try:
        model.feature_map.save(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return model.feature_map, False
