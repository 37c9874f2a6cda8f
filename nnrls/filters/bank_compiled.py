"""The compiled backend of :class:`~nnrls.filters.RLSPAABank` (numba, the ``fast`` extra).

The J filters' states are the rows of one (J, size) array of the single filter's flat
buffers (:class:`~nnrls.filters.flat.FlatLayout`), and one compiled loop calls the
single filter's fused kernel (:func:`~nnrls.filters.compiled.kron_flat_step`) on each
row: the same arithmetic as ``RLSPAAFilter(backend="compiled")``, joint by joint, with
none of Python's per-call overhead. A frame with unobserved joints (a mask) takes the
numpy path of the bank for that frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray
from .compiled import OK, available, constants, flags, kron_flat_step, require
from .flat import FlatLayout

__all__ = ["CompiledBank", "bank_flat_step"]


def _bank_flat_step(
    bufs: FloatArray,
    consts: FloatArray,
    flg: Any,
    phis: FloatArray,
    zs: FloatArray,
    outs: FloatArray,
    status: Any,
) -> None:  # pragma: no cover - compiled
    for j in range(bufs.shape[0]):
        status[j] = kron_flat_step(bufs[j], consts[j], flg, phis[j], zs[j], outs[j])


bank_flat_step: Any = _bank_flat_step
if available():  # pragma: no cover - depends on the environment
    import numba

    bank_flat_step = numba.njit(cache=True, nogil=True)(_bank_flat_step)


class CompiledBank:
    """Packing a bank's state into the kernel's buffers and stepping them."""

    def __init__(self, m: int, n: int, w: int, c: Any) -> None:
        require()
        self.layout = FlatLayout(m, n, w, c.msee)
        J = c.W.shape[0]
        self.consts = np.stack([constants(c.lam1, c.lam2, c.R0, c.W[j], c.W[j]) for j in range(J)])
        self.flags = flags(m, n, w, c.information, c.msee, c.drift, True)
        self.shape = (J, m, n, w)

    def _view(self, bufs: FloatArray, name: str, shape: tuple[int, ...]) -> FloatArray:
        a, b = self.layout.parts[name]
        out: FloatArray = bufs[:, a:b].reshape(shape)
        return out

    def pack(self, state: Any) -> FloatArray:
        """The (J, size) buffers of a :class:`~nnrls.filters.bank.BankState`."""
        J = self.shape[0]
        bufs = np.zeros((J, self.layout.size))
        parts = {"theta": state.theta, "G": state.gain}
        if self.layout.msee:
            parts.update(N=state.N, E=state.E, ib=state.innov, gb=state.gains)
        for name, value in parts.items():
            a, b = self.layout.parts[name]
            bufs[:, a:b] = np.asarray(value).reshape(J, -1)
        a, _ = self.layout.parts["counts"]
        bufs[:, a], bufs[:, a + 1], bufs[:, a + 2] = state.n_changes, state.pos, state.k
        return bufs

    def unpack(self, bufs: FloatArray) -> dict[str, Any]:
        """The fields of a BankState held in `bufs` (views; zeros for the parts an MSEE
        that is off does not keep)."""
        J, m, n, w = self.shape
        if self.layout.msee:
            N, E = self._view(bufs, "N", (J, n, n)), self._view(bufs, "E", (J, m, n))
            ib, gb = self._view(bufs, "ib", (J, w, m)), self._view(bufs, "gb", (J, w, n))
        else:
            N, E = np.zeros((J, n, n)), np.zeros((J, m, n))
            ib, gb = np.zeros((J, w, m)), np.zeros((J, w, n))
        a, _ = self.layout.parts["counts"]
        return {
            "theta": self._view(bufs, "theta", (J, m, n)),
            "gain": self._view(bufs, "G", (J, n, n)),
            "N": N, "E": E, "innov": ib, "gains": gb,
            "n_changes": bufs[:, a].copy(), "pos": bufs[:, a + 1].copy(),
            "k": bufs[:, a + 2].astype(np.int64),
        }  # fmt: skip

    def step(self, bufs: FloatArray, z: FloatArray, phi: FloatArray) -> tuple[FloatArray, Any]:
        """New buffers and each filter's status (0: healthy)."""
        outs = np.empty_like(bufs)
        status = np.zeros(bufs.shape[0], dtype=np.int64)
        bank_flat_step(bufs, self.consts, self.flags, phi, z, outs, status)
        return outs, status != OK

    def outputs(self, outs: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The step's innovations (J, m), their covariances (J, m, m) and gains (J, n)."""
        J, m, n, _ = self.shape
        return (
            self._view(outs, "innov", (J, m)),
            self._view(outs, "S", (J, m, m)),
            self._view(outs, "K", (J, n)),
        )
