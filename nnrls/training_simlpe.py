"""siMLPe's offline training (torch, imported only here and only inside functions).

The model of :mod:`nnrls.predictors.simlpe` as a torch module (:func:`build_simlpe`), trained
as the official code trains it (Guo et al., WACV 2023; ``exps/baseline_h36m/train.py`` of
``github.com/dulucas/siMLPe``): Adam with weight decay 1e-4, a learning rate for the first three
quarters of the iterations and 1e-5 after, the loss
``mean ||p_hat - p|| + mean ||v_hat - v||`` (positions and velocities of every joint of
the predicted frames 1..h_L), every window reversed in time with probability 1/2 (their
data augmentation). Fewer iterations and blocks than theirs (:class:`SiMLPeConfig`).
Seeded and deterministic on the CPU; exported to :class:`~nnrls.predictors.simlpe.
SiMLPeWeights` (numpy) and cached in ``cache_dir()/models`` by configuration, data and
version (:func:`train_simlpe_cached`).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import FloatArray, check_int
from .data.directory import TRAINING_CODE, cache_dir, code_hash
from .predictors.simlpe import LN_EPS, SiMLPeWeights, dct_matrix

try:
    from importlib.metadata import version

    __version__ = version("nnrls")
except Exception:  # pragma: no cover - not installed
    __version__ = "0+unknown"

#: The modules whose code makes a siMLPe network (besides :data:`~nnrls.training.TRAINING_CODE`).
SIMLPE_CODE = ("training_simlpe.py", "predictors/simlpe.py")

__all__ = ["SiMLPeConfig", "build_simlpe", "export_simlpe", "train_simlpe", "train_simlpe_cached"]


@dataclass(frozen=True)
class SiMLPeConfig:
    """siMLPe's training settings (the paper's in brackets).

    n_blocks: temporal FC blocks [48]; iterations: optimiser steps [40000]; batch [256];
    lr, lr_final: Adam's rate, and the rate of the last quarter [3e-4, 1e-5] (ours is
    higher, for the 100 times fewer iterations);
    weight_decay [1e-4]; reverse: time-reversal augmentation [True]; seed.
    """

    n_blocks: int = 6
    iterations: int = 400
    batch: int = 32
    lr: float = 1e-3
    lr_final: float = 1e-5
    weight_decay: float = 1e-4
    reverse: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("n_blocks", "iterations", "batch", "seed"):
            check_int(name, getattr(self, name), minimum=0 if name == "seed" else 1)


def build_simlpe(n_past: int, n_joints: int, leads: tuple[int, ...], n_blocks: int) -> Any:
    """The torch module (float64) of siMLPe with lead times `leads` (see the module)."""
    import torch
    from torch import nn

    D, N, H = 3 * n_joints, n_past, int(leads[-1])

    class SiMLPe(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.fc_in = nn.Linear(D, D)
            self.blocks = nn.ModuleList([nn.Linear(N, N) for _ in range(n_blocks)])
            self.alpha = nn.Parameter(torch.ones(n_blocks, D))
            self.beta = nn.Parameter(torch.zeros(n_blocks, D))
            self.fc_out = nn.Linear(N, H)
            for fc in [*self.blocks, self.fc_out]:  # the official initialisation
                nn.init.xavier_uniform_(fc.weight, gain=1e-8)
                nn.init.constant_(fc.bias, 0.0)
            self.register_buffer("dct", torch.tensor(dct_matrix(N)))
            self.register_buffer("idct", torch.tensor(dct_matrix(H).T.copy()))

        def forward(self, P: Any) -> Any:
            """Windows (B, N, J, 3) -> frames 1..H (B, H, J, 3)."""
            B = P.shape[0]
            c = P[:, -1].mean(dim=1)
            X = (P - c[:, None, None, :]).reshape(B, N, D)
            Z = torch.einsum("tn,bnd->bdt", self.dct, X)
            Y = torch.einsum("ed,bdt->bet", self.fc_in.weight, Z) + self.fc_in.bias[None, :, None]
            for b, fc in enumerate(self.blocks):
                U = fc(Y)
                mu = U.mean(dim=1, keepdim=True)
                var = ((U - mu) ** 2).mean(dim=1, keepdim=True)
                Y = (
                    Y
                    + (U - mu) / torch.sqrt(var + LN_EPS) * self.alpha[b][None, :, None]
                    + (self.beta[b][None, :, None])
                )
            coef = self.fc_out(Y)  # (B, D, H)
            frames = torch.einsum("ts,bds->btd", self.idct, coef)
            return frames.reshape(B, H, n_joints, 3) + P[:, -1:]

    return SiMLPe().double()


def export_simlpe(model: Any, leads: tuple[int, ...]) -> SiMLPeWeights:
    """The numpy arrays of a trained module (float64)."""

    def a(t: Any) -> FloatArray:
        out: FloatArray = t.detach().cpu().double().numpy().copy()
        return out

    return SiMLPeWeights(
        w_in=a(model.fc_in.weight), b_in=a(model.fc_in.bias),
        w_blocks=np.stack([a(f.weight) for f in model.blocks]),
        b_blocks=np.stack([a(f.bias) for f in model.blocks]),
        ln_alpha=a(model.alpha), ln_beta=a(model.beta),
        w_out=a(model.fc_out.weight), b_out=a(model.fc_out.bias),
        leads=np.asarray(leads, dtype=int),
    )  # fmt: skip


def train_simlpe(
    P: Any, Y: Any, leads: tuple[int, ...], config: SiMLPeConfig = SiMLPeConfig()
) -> SiMLPeWeights:
    """Train on windows P (S, N, J, 3) and their next h_L frames Y (S, h_L, J, 3)
    (:func:`~nnrls.predictors.simlpe.windows`); float32 while training, one thread,
    deterministic, torch's global state restored."""
    import torch

    P = np.asarray(P, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if P.ndim != 4 or Y.ndim != 4 or len(P) != len(Y) or Y.shape[1] != leads[-1]:
        raise ValueError(f"P (S, N, J, 3) and Y (S, {leads[-1]}, J, 3) expected, got "
                         f"{P.shape} and {Y.shape}")  # fmt: skip
    det = torch.are_deterministic_algorithms_enabled()
    threads = torch.get_num_threads()
    rng_state = torch.random.get_rng_state()
    try:
        torch.use_deterministic_algorithms(True)
        torch.set_num_threads(1)
        torch.manual_seed(config.seed)
        model = build_simlpe(P.shape[1], P.shape[2], leads, config.n_blocks).float()
        _fit(model, torch.tensor(P, dtype=torch.float32), torch.tensor(Y, dtype=torch.float32),
             config)  # fmt: skip
    finally:
        torch.use_deterministic_algorithms(det)
        torch.set_num_threads(threads)
        torch.random.set_rng_state(rng_state)
    return export_simlpe(model, leads)


def _fit(model: Any, P: Any, Y: Any, config: SiMLPeConfig) -> None:
    import torch

    from .training import _Adam  # torch.optim.Adam's update, bitwise, with less overhead

    gen = torch.Generator().manual_seed(config.seed)
    params = list(model.parameters())
    opt = _Adam(params, config.lr, config.weight_decay)
    full = torch.cat([P, Y], dim=1)  # the whole window, for the time reversal
    N, S = P.shape[1], P.shape[0]
    switch = (3 * config.iterations) // 4
    for it in range(config.iterations):
        if it == switch:
            opt.lr = config.lr_final
        idx = torch.randint(0, S, (min(config.batch, S),), generator=gen)
        w = full[idx]
        if config.reverse:
            flip = torch.rand(len(idx), generator=gen) < 0.5
            w = torch.where(flip[:, None, None, None], torch.flip(w, dims=[1]), w)
        pred = model(w[:, :N])
        truth = w[:, N:]
        loss = torch.linalg.norm(pred - truth, dim=-1).mean()
        dv = (pred[:, 1:] - pred[:, :-1]) - (truth[:, 1:] - truth[:, :-1])
        if dv.shape[1]:
            loss = loss + torch.linalg.norm(dv, dim=-1).mean()
        for p in params:
            p.grad = None
        loss.backward()
        with torch.no_grad():
            opt.step([p.grad for p in params])


def train_simlpe_cached(
    P: Any,
    Y: Any,
    leads: tuple[int, ...],
    config: SiMLPeConfig = SiMLPeConfig(),
    *,
    name: str = "simlpe",
    cache: Path | None = None,
) -> tuple[SiMLPeWeights, bool]:
    """Train once per (configuration, windows, version); ``(weights, loaded)``."""
    P = np.ascontiguousarray(P, dtype=float)
    Y = np.ascontiguousarray(Y, dtype=float)
    h = hashlib.sha256()
    for arr in (P, Y):
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    spec = {"config": asdict(config), "leads": list(leads), "data": h.hexdigest(),
            "v": __version__, "model": "simlpe-1",
            "code": code_hash(*TRAINING_CODE, *SIMLPE_CODE)}  # fmt: skip
    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]
    folder = cache if cache is not None else cache_dir() / "models"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}-{key}.npz"
    if path.is_file():
        try:
            return SiMLPeWeights.load(path), True
        except ValueError:
            path.unlink(missing_ok=True)
    weights = train_simlpe(P, Y, leads, config)
    tmp = folder / f".{name}-{key}.{os.getpid()}.tmp.npz"
    try:
        weights.save(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return weights, False
