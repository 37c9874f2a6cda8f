"""State persistence and printing of the RLS-PAA filters (a mixin of the base class)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray, as_finite_array


class RLSPAAStateMixin:
    """``state_dict``, ``load_state_dict`` and ``__repr__`` for :class:`RLSPAABase`."""

    n_params: int
    n_outputs: int
    k: int
    F0: FloatArray
    y: FloatArray | None
    S: FloatArray | None
    _theta_shape: tuple[int, ...]
    _gain_dim: int
    _theta: FloatArray
    _F: FloatArray
    _F0_inv: FloatArray
    _W: FloatArray
    _E: FloatArray
    _changes: FloatArray
    _n_changes: int
    _change_pos: int
    _cov_kind: str
    _N: FloatArray | None
    _C: FloatArray | None
    _W_factor: FloatArray | None

    def _reset_outputs(self) -> None:
        raise NotImplementedError

    @property
    def log_likelihood(self) -> float:
        raise NotImplementedError

    # ------------------------------------------------------------------ persistence
    _CONFIG = ("lam1", "lam2", "window", "msee", "drift", "anti_windup", "max_trace")

    def state_dict(self) -> dict[str, Any]:
        """The complete state as plain numpy arrays and scalars (copies)."""
        state: dict[str, Any] = {name: getattr(self, name) for name in self._CONFIG}
        state.update(
            theta=self._theta.copy(),
            F=self._F.copy(),
            F0=self.F0.copy(),
            W=self._W.copy(),
            E=self._E.copy(),
            changes=self._changes.copy(),
            n_changes=self._n_changes,
            change_pos=self._change_pos,
            k=self.k,
            cov_kind=self._cov_kind,
            N=None if self._N is None else self._N.copy(),
            C=None if self._C is None else self._C.copy(),
            W_factor=None if self._W_factor is None else self._W_factor.copy(),
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; the filter then continues bit-identically.

        Every entry is checked before anything is assigned, so a bad state raises
        ValueError and leaves the filter as it was.
        """
        required = {
            "theta",
            "F",
            "F0",
            "W",
            "E",
            "changes",
            "n_changes",
            "change_pos",
            "k",
            "cov_kind",
            "N",
            "C",
            *self._CONFIG,
        }
        missing = required - set(state)
        if missing:
            raise ValueError(f"state is missing the keys {sorted(missing)}")
        g, p, m = self._gain_dim, self.n_params, self.n_outputs
        theta = as_finite_array("state['theta']", state["theta"], self._theta_shape)
        F = as_finite_array("state['F']", state["F"], (g, g))
        F0 = as_finite_array("state['F0']", state["F0"], (g, g))
        W = as_finite_array("state['W']", state["W"], (m, m))
        E = as_finite_array("state['E']", state["E"], (p,))
        changes = np.array(state["changes"], dtype=float)
        if changes.ndim != 2 or changes.shape[1] != p:
            raise ValueError(
                f"state['changes'] must have shape (window, {p}), got {changes.shape}"
            )
        kind = str(state["cov_kind"])
        if kind not in ("factored", "central", "literal", "off"):
            raise ValueError(f"state['cov_kind'] must be a covariance kind, got {kind!r}")
        N = None if state["N"] is None else as_finite_array("state['N']", state["N"], (g, g))
        C = None if state["C"] is None else as_finite_array("state['C']", state["C"], (p, p))
        wf = state.get("W_factor")
        W_factor = None if wf is None else as_finite_array("state['W_factor']", wf, (m, m))
        if (kind == "factored" and (N is None or W_factor is None)) or (
            kind in ("central", "literal") and C is None
        ):
            raise ValueError(f"state of kind {kind!r} lacks its covariance")
        for name in self._CONFIG:
            setattr(self, name, state[name])
        self._theta, self._F, self.F0, self._W, self._E = theta, F, F0, W, E
        self._F0_inv = np.linalg.inv(F0)
        self._changes = changes
        self._n_changes = int(state["n_changes"])
        self._change_pos = int(state["change_pos"])
        self.k = int(state["k"])
        self._cov_kind = kind
        self._N, self._C, self._W_factor = N, C, W_factor
        self._reset_outputs()

    def __repr__(self) -> str:
        lines = [f"{type(self).__name__} object"]
        for name in (
            "n_params",
            "n_outputs",
            "lam1",
            "lam2",
            "window",
            "msee",
            "anti_windup",
            "k",
        ):
            lines.append(f"{name} = {getattr(self, name)!r}")
        for name, arr in (
            ("theta", self._theta),
            ("F", self._F),
            ("W", self._W),
            ("E", self._E),
            ("y", self.y),
            ("S", self.S),
        ):
            body = (
                "None"
                if arr is None
                else np.array2string(
                    np.asarray(arr), precision=4, threshold=20, edgeitems=2
                ).replace("\n", "\n" + " " * (len(name) + 3))
            )
            lines.append(f"{name} = {body}")
        lines.append(f"log-likelihood = {self.log_likelihood}")
        return "\n".join(lines)
