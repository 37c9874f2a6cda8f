"""Saving and restoring RLS-PAA filters: plain dictionaries, every entry checked.

``state_dict()`` gives the complete state as numpy arrays and scalars; a filter's
``load_state_dict`` checks every entry before anything is assigned (a bad entry raises
ValueError naming it and leaves the filter as it was). :data:`KRON_FORMAT` is the
format of :class:`~nnrls.filters.RLSPAAFilter` (J filters, the MSEE as its factor N);
the previous format, ``nnrls-rlspaa-3`` (one filter), is migrated when its MSEE was the
factored one or off, and refused with a message saying how to re-save otherwise.
:data:`LINEAR_FORMAT` is :class:`~nnrls.filters.LinearRLSPAAFilter`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray, as_covariance, as_finite_array
from .config import RLSPAAConfig
from .rls_paa_step import GAIN_LIMIT, KronState

__all__ = ["KRON_FORMAT", "LINEAR_FORMAT", "check_int_entry", "check_matrix",
    "kron_from_dict", "kron_to_dict", "options_from_dict"]  # fmt: skip

KRON_FORMAT = "nnrls-rlspaa-4"
LINEAR_FORMAT = "nnrls-rlspaa-linear-4"
PREVIOUS_FORMAT = "nnrls-rlspaa-3"
OPTIONS = ("lam1", "lam2", "window", "msee", "drift", "anti_windup", "on_divergence")
_KRON_KEYS = (*OPTIONS, "theta", "theta0", "gain_kind", "gain", "F0", "W", "k", "n_changes",
              "change_pos")  # fmt: skip


def check_int_entry(name: str, value: Any, low: int, high: int) -> Any:
    """An integer entry (or array of them) within [low, high], or ValueError."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iu" or isinstance(value, bool):
        raise ValueError(f"state[{name!r}] must be an integer, got {value!r}")
    if arr.size and not (low <= arr.min() and arr.max() <= high):
        raise ValueError(f"state[{name!r}] must be in {low}..{high}, got {value!r}")
    return arr.astype(np.int64)


#: Entries above MAX_MAGNITUDE allowed: F of plain forgetting winds up, N with it.
_WIND_UP = {"gain": GAIN_LIMIT, "N": GAIN_LIMIT}


def check_matrix(name: str, value: Any, dim: int, *, definite: bool = False) -> FloatArray:
    """A finite symmetric PSD (PD) (dim, dim) entry of a state dict, or ValueError."""
    key = f"state[{name!r}]"
    try:
        limit = _WIND_UP.get(name, MAX_MAGNITUDE)
        arr = as_finite_array(key, value, (dim, dim), limit=limit)
        return as_covariance(key, arr, dim, definite=definite, limit=limit)
    except (TypeError, ValueError) as exc:
        raise ValueError(str(exc)) from exc


def _array(name: str, value: Any, shape: tuple[int, ...]) -> FloatArray:
    try:
        limit = _WIND_UP.get(name, MAX_MAGNITUDE)
        return as_finite_array(f"state[{name!r}]", value, shape, limit=limit)
    except (TypeError, ValueError) as exc:
        raise ValueError(str(exc)) from exc


def options_from_dict(d: Any, required: tuple[str, ...], fmt: str) -> RLSPAAConfig:
    """The options of a state dict, after checking its type, keys and format."""
    if not isinstance(d, dict):
        raise TypeError(f"state must be a dict from state_dict(), got {type(d).__name__}")
    missing = set(required) - set(d)
    if missing:
        raise ValueError(f"state is missing the keys {sorted(missing)}")
    if d.get("format", fmt) != fmt:
        raise ValueError(f"state['format'] must be {fmt!r}, got {d['format']!r}")
    try:
        return RLSPAAConfig(**{name: d[name] for name in OPTIONS})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"state holds an invalid option: {exc}") from exc


def kron_to_dict(
    s: KronState, cfg: RLSPAAConfig, F0: FloatArray, theta0: FloatArray, W: FloatArray
) -> dict[str, Any]:
    """The state of an RLSPAAFilter (J filters) as plain arrays (copies)."""
    out: dict[str, Any] = {"format": KRON_FORMAT}
    out.update({name: getattr(cfg, name) for name in OPTIONS})
    out.update(
        theta=s.theta.copy(),
        theta0=theta0.copy(),
        gain_kind="information" if cfg.anti_windup == "regularized" else "covariance",
        gain=s.gain.copy(),
        F0=F0.copy(),
        W=W.copy(),
        k=s.k.copy(),
        n_changes=s.n_changes.copy(),
        change_pos=s.pos.copy(),
    )
    for key, value in (
        ("N", s.N),
        ("E", s.E),
        ("changes_innov", s.innov),
        ("changes_gain", s.gains),
    ):
        out[key] = None if value is None else value.copy()
    return out


def _migrate(d: dict[str, Any], m: int, n: int) -> dict[str, Any]:
    """A single filter's state of format nnrls-rlspaa-3, in the current format."""
    kind = d.get("msee_kind")
    W = np.asarray(d.get("W"), dtype=float)
    if kind == "factored" and not np.array_equal(np.asarray(d.get("W_factor")), W):
        kind = "central"  # the factor was built with another W than the filter's
    if kind not in (None, "factored"):
        raise ValueError(
            f"this state (format {PREVIOUS_FORMAT!r}) carries a dense MSEE (msee_kind "
            f"{kind!r}: a given X_theta0, a per-step var_w or an assigned P), which "
            "RLSPAAFilter no longer keeps (its MSEE is P = W kron N): re-save it from a "
            "filter built without them, or use LinearRLSPAAFilter with "
            "H = kron(eye(n_outputs), phi) for a dense MSEE"
        )
    out = {**d, "format": KRON_FORMAT}
    for key in ("theta", "theta0", "gain", "W", "N", "changes_innov", "changes_gain"):
        if d.get(key) is not None:
            out[key] = np.asarray(d[key], dtype=float)[None]
    out["F0"] = np.asarray(d["F0"], dtype=float)
    if kind is None:
        out["N"] = out["E"] = out["changes_innov"] = out["changes_gain"] = None
    else:
        out["E"] = _array("E", d.get("E"), (m * n,)).reshape(1, m, n)
    for key in ("k", "n_changes", "change_pos"):
        out[key] = (
            np.asarray([d.get(key)]) if isinstance(d.get(key), (int, np.integer)) else d.get(key)
        )
    return out


def kron_from_dict(
    d: Any, shape: tuple[int, int, int], axis: bool
) -> tuple[RLSPAAConfig, FloatArray, FloatArray, FloatArray, KronState]:
    """Check an RLSPAAFilter state dict completely (nothing is assigned here).

    Returns the options, F0, theta0, W and the state, for a filter of `shape` (J, m, n).
    """
    J, m, n = shape
    if isinstance(d, dict) and d.get("format") == PREVIOUS_FORMAT and J == 1 and not axis:
        missing = set(_KRON_KEYS) - set(d)
        if missing:
            raise ValueError(f"state is missing the keys {sorted(missing)}")
        d = _migrate(d, m, n)
    cfg = options_from_dict(d, _KRON_KEYS, KRON_FORMAT)
    if cfg.msee not in ("structured", "off"):
        raise ValueError(f"state['msee'] must be 'structured' or 'off', got {cfg.msee!r}")
    kind = "information" if cfg.anti_windup == "regularized" else "covariance"
    if d["gain_kind"] != kind:
        raise ValueError(
            f"state['gain_kind'] must be {kind!r} for anti_windup={cfg.anti_windup!r}, "
            f"got {d['gain_kind']!r}"
        )
    theta = _array("theta", d["theta"], (J, m, n))
    theta0 = _array("theta0", d["theta0"], (J, m, n))
    G = _array("gain", d["gain"], (J, n, n))
    for j in range(J):
        check_matrix("gain", G[j], n)
        if np.any(np.diag(G[j]) <= 0.0):
            raise ValueError("state['gain'] must be positive definite (a diagonal entry is <= 0)")
    F0 = check_matrix("F0", d["F0"], n, definite=True)
    W = _array("W", d["W"], (J, m, m))
    for j in range(J):
        check_matrix("W", W[j], m)
    w = cfg.window
    k = check_int_entry("k", d["k"], 0, np.iinfo(np.int64).max).reshape(-1)
    nc = check_int_entry("n_changes", d["n_changes"], 0, w).reshape(-1)
    pos = check_int_entry("change_pos", d["change_pos"], 0, w - 1).reshape(-1)
    if not k.shape == nc.shape == pos.shape == (J,):
        raise ValueError(f"state['k'], ['n_changes'] and ['change_pos'] must have shape ({J},)")
    parts: list[FloatArray | None] = [None, None, None, None]
    if cfg.msee == "structured":
        for i, (key, shp) in enumerate(
            (("N", (n, n)), ("E", (m, n)), ("changes_innov", (w, m)), ("changes_gain", (w, n)))
        ):
            if d.get(key) is None:
                raise ValueError(f"state is missing the keys ['{key}']")
            parts[i] = _array(key, d[key], (J, *shp))
        N = parts[0]
        if N is not None:
            for j in range(J):
                check_matrix("N", N[j], n)
    state = KronState(theta, G, parts[0], parts[1], parts[2], parts[3], nc, pos, k)
    return cfg, F0, theta0, W, state
