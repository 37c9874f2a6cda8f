"""What the filters share to behave as filterpy's: read-only views, likelihoods, batches.

A filter hands out its state (``f.theta``, ``f.gain``, ``f.x``, ...) as :class:`ReadOnlyArray`
views. Writing into one (``f.gain[0, 0] = -7``) raises a :class:`ValueError` that says how to
change the state instead (assign a whole new value, which the filter validates). In-place
arithmetic returns a new array, so that ``f.gain *= 10`` is ``f.gain = f.gain * 10`` and goes
through the same validation, as it does for filterpy's attributes. Anything computed from
a read-only view (``f.P + 1``, ``np.linalg.inv(f.gain)``, ``f.gain.copy()``) is an ordinary,
writable array.

:class:`Likelihoods` gives filterpy's lazy ``log_likelihood``, ``likelihood`` and
``mahalanobis`` of the last innovation; :func:`guarded_setattr` refuses to set an
attribute the filter does not have (``f.Q = ...``), naming those it has;
:class:`RLSPAABatchResult` is what ``batch_filter`` returns.
"""

from __future__ import annotations

import copy
import operator
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from types import MemberDescriptorType
from typing import Any, ClassVar

import numpy as np

from ..gaussian import log_pdf

__all__ = ["Likelihoods", "RLSPAABatchResult", "ReadOnlyArray", "Track", "filter_repr",
    "guarded_setattr", "read_only", "run_batch"]  # fmt: skip


def _unwrap(x: Any) -> Any:
    if isinstance(x, ReadOnlyArray):
        return np.asarray(x)
    if isinstance(x, (list, tuple)):
        return type(x)(_unwrap(v) for v in x)
    return x


class ReadOnlyArray(np.ndarray):
    """A non-writable view of a filter's state whose errors say what to do instead."""

    _attr: str = "this array"

    def __array_finalize__(self, obj: Any) -> None:
        self._attr = getattr(obj, "_attr", "this array")

    def _refuse(self) -> ValueError:
        name = self._attr
        return ValueError(
            f"{name} is a read-only view of the filter's state; assign a whole new value "
            f"instead (e.g. f.{name} = new), which is validated"
        )

    def __setitem__(self, key: Any, value: Any) -> None:
        raise self._refuse()

    def __array_ufunc__(self, ufunc: Any, method: str, *inputs: Any, **kwargs: Any) -> Any:
        out = kwargs.get("out")
        if out is not None and any(isinstance(o, ReadOnlyArray) for o in out):
            raise self._refuse()
        args = [np.asarray(x) if isinstance(x, ReadOnlyArray) else x for x in inputs]
        return getattr(ufunc, method)(*args, **kwargs)

    def __array_function__(self, func: Any, types: Any, args: Any, kwargs: Any) -> Any:
        # numpy functions (np.zeros_like, np.linalg.inv, ...) see ordinary arrays
        return func(*_unwrap(args), **{k: _unwrap(v) for k, v in kwargs.items()})

    def __array_wrap__(self, arr: Any, context: Any = None, return_scalar: bool = False) -> Any:
        base = np.asarray(arr)
        return base[()] if return_scalar else base

    def copy(self, order: Any = "C") -> np.ndarray:  # type: ignore[override]
        """A writable copy (an ordinary ndarray)."""
        return np.array(self, order=order)

    def astype(self, *args: Any, **kwargs: Any) -> np.ndarray:
        """A converted copy (an ordinary ndarray)."""
        return np.asarray(self).astype(*args, **kwargs)


def _inplace(op: Callable[[Any, Any], Any]) -> Callable[[ReadOnlyArray, Any], Any]:
    def method(self: ReadOnlyArray, other: Any) -> Any:
        return op(np.asarray(self), other)

    return method


for _name, _op in (
    ("__iadd__", operator.add),
    ("__isub__", operator.sub),
    ("__imul__", operator.mul),
    ("__itruediv__", operator.truediv),
    ("__ifloordiv__", operator.floordiv),
    ("__ipow__", operator.pow),
    ("__imatmul__", operator.matmul),
):
    setattr(ReadOnlyArray, _name, _inplace(_op))


def read_only(arr: np.ndarray, name: str) -> ReadOnlyArray:
    """A :class:`ReadOnlyArray` view of `arr` named `name` (no copy)."""
    view = arr.view(ReadOnlyArray)
    view.flags.writeable = False
    view._attr = name
    return view


def filter_repr(obj: Any, scalars: dict[str, Any], arrays: dict[str, Any]) -> str:
    """filterpy's style of ``repr``: one ``name = value`` line per attribute."""
    lines = [f"{type(obj).__name__} object"]
    lines += [f"{name} = {value!r}" for name, value in scalars.items()]
    for name, arr in arrays.items():
        body = (
            "None"
            if arr is None
            else np.array2string(np.asarray(arr), precision=4, threshold=20, edgeitems=2).replace(
                "\n", "\n" + " " * (len(name) + 3)
            )
        )
        lines.append(f"{name} = {body}")
    lines.append(f"log-likelihood = {getattr(obj, 'log_likelihood', float('nan'))}")
    return "\n".join(lines)


def guarded_setattr(obj: Any, name: str, value: Any) -> None:
    """``obj.name = value`` if `obj` has that attribute (a slot or a settable property),
    else an AttributeError naming the attributes that can be set."""
    cls = type(obj)
    attr = getattr(cls, name, None)
    settable = isinstance(attr, property) and attr.fset is not None
    if settable or name.startswith("_") or isinstance(attr, MemberDescriptorType):
        object.__setattr__(obj, name, value)
        return
    names = sorted(
        k
        for k in dir(cls)
        if not k.startswith("_")
        and isinstance(getattr(cls, k), property)
        and getattr(cls, k).fset is not None
    )
    what = "is read-only" if attr is not None else "is not an attribute of this filter"
    raise AttributeError(
        f"{cls.__name__}.{name} {what}; the attributes that can be set are {names}"
    )


class Track:
    """What a filter changes at every step, in one holder (plain slots, cheap to set).

    The states are never changed in place while the filter can hand them out; ``buf``
    and ``prev`` are the compiled kernel's buffers holding ``state`` and ``prior_of``
    (or None), ``pool`` the spare ones. A copy (deep, or pickled) copies the arrays and
    starts with fresh buffers.
    """

    __slots__ = ("K", "S", "buf", "ll", "out", "pool", "post", "prev", "prior", "prior_of",
                 "state", "y", "z")  # fmt: skip

    def __init__(self, state: Any, z: Any = None) -> None:
        self.state = self.prior = self.prior_of = self.post = state
        self.out: Any = None
        self.z: Any = z
        self.y: Any = None
        self.S: Any = None
        self.K: Any = None
        self.ll: float | None = None
        self.buf: Any = None
        self.prev: Any = None
        self.pool: list[Any] = []

    def copy(self) -> Track:
        new = Track.__new__(Track)
        for name in Track.__slots__:
            setattr(new, name, getattr(self, name))
        return new

    def __deepcopy__(self, memo: dict[int, Any]) -> Track:
        new = Track.__new__(Track)
        for name in Track.__slots__:
            setattr(new, name, copy.deepcopy(getattr(self, name), memo))
        new.buf, new.prev, new.pool = None, None, []
        return new

    def __getstate__(self) -> Any:
        state = {name: getattr(self, name) for name in Track.__slots__}
        return None, state | {"buf": None, "prev": None, "pool": []}


class Likelihoods:
    """filterpy's lazy likelihoods of the last innovation ``y`` under N(0, ``S``).

    The class using it provides ``y``, ``S``, a :class:`Track` ``_t`` (whose ``ll``
    caches the value) and the reset count ``_n_resets`` (read-only as ``n_resets``).
    """

    __slots__ = ()
    _renamed_slots: ClassVar[dict[str, str]] = {"n_resets": "_n_resets"}  # older model files
    _t: Track
    _n_resets: int
    y: Any
    S: Any

    @property
    def n_resets(self) -> int:
        """Filters reset after a failed health check (``on_divergence="reset"``)."""
        return self._n_resets

    @property
    def log_likelihood(self) -> float:
        """Log-likelihood of the last innovation under N(0, S) (NaN without one)."""
        if self._t.ll is None:
            y, S = np.asarray(self.y), np.asarray(self.S)
            ok = y.ndim == 1 and np.isfinite(y).all() and np.isfinite(S).all()
            self._t.ll = log_pdf(y, S) if ok else float("nan")
        return self._t.ll

    @property
    def likelihood(self) -> float:
        """exp(log_likelihood), floored at the smallest positive float like filterpy."""
        ll = self.log_likelihood
        return float(max(np.exp(ll), np.finfo(float).tiny)) if np.isfinite(ll) else ll

    @property
    def mahalanobis(self) -> float:
        """Mahalanobis distance of the last innovation, sqrt(y^T S^-1 y) (NaN without one)."""
        y, S = np.asarray(self.y), np.asarray(self.S)
        if y.ndim != 1 or not (np.isfinite(y).all() and np.isfinite(S).all()):
            return float("nan")
        return float(np.sqrt(y @ np.linalg.lstsq(S, y, rcond=None)[0]))


def _frozen(a: Any) -> Any:
    out = np.array(a)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class RLSPAABatchResult:
    """What ``batch_filter`` returns: one row per step, read-only arrays.

    Unpacks as filterpy's ``batch_filter`` result, the state (the parameters x) and its
    covariance P after each update and after each predict:
    ``means, covariances, means_p, covariances_p = f.batch_filter(zs, phis)``.

    Attributes
    ----------
    forecasts : numpy.ndarray, shape (T, n_outputs)
        A-priori forecasts :math:`\\hat x(k+1|k)`, made before the update of step k.
    forecast_covariances : numpy.ndarray, shape (T, n_outputs, n_outputs)
        Their MSEE :math:`X_{xx}(k+1|k)` (the noise W alone when the MSEE is off).
    innovations : numpy.ndarray, shape (T, n_outputs)
        A-priori errors ``z - forecast``; NaN where the measurement was missing.
    log_likelihoods : numpy.ndarray, shape (T,)
        Gaussian log-likelihood of each innovation; NaN where missing.
    thetas : numpy.ndarray
        Parameters after each step, ``(T,) + theta.shape``.
    gains : numpy.ndarray or None
        The paper's adaptation gain F after each step when ``store_gain=True``.
    means, covariances, means_p, covariances_p : numpy.ndarray
        filterpy's names: x and P after each update and after each predict (P is None
        with the MSEE off).
    """

    forecasts: Any
    forecast_covariances: Any
    innovations: Any
    log_likelihoods: Any
    thetas: Any
    means: Any
    means_p: Any
    gains: Any = None
    #: the covariance's compact parts after each update and predict, and how to expand them
    _parts: tuple[list[Any], list[Any], Callable[[Any], Any]] | None = None

    def _expand(self, which: int) -> Any:
        if self._parts is None:
            return None
        rows: list[Any] = self._parts[which]  # type: ignore[assignment]
        expand = self._parts[2]
        return _frozen([expand(p) for p in rows])

    @property
    def covariances(self) -> Any:
        """P after each update, (T, p, p) (computed on access; None with the MSEE off)."""
        return self._expand(0)

    @property
    def covariances_p(self) -> Any:
        """P after each predict, (T, p, p) (computed on access; None with the MSEE off)."""
        return self._expand(1)

    def __iter__(self) -> Iterator[Any]:
        return iter((self.means, self.covariances, self.means_p, self.covariances_p))


def run_batch(
    f: Any, zs: Sequence[Any] | Any, hs: Sequence[Any] | Any, store_gain: bool
) -> RLSPAABatchResult:
    """filterpy's ``batch_filter`` loop through `f`'s own API (every row checked first).

    For each row: ``predict()``, ``predict_measurement(h)``, ``update(z, h)``. A row
    that fails, or a step that is refused, leaves `f` as it was before the batch.
    """
    for name, seq in (("zs", zs), ("the features", hs)):  # sized and indexable
        if not hasattr(seq, "__len__") or not hasattr(seq, "__getitem__") or isinstance(seq, str):
            raise TypeError(f"{name} must be a sequence of rows, got {type(seq).__name__}")
    if len(zs) != len(hs) or len(zs) == 0:
        raise ValueError(f"zs and the features must have the same length, at least 1, got "
                         f"{len(zs)} and {len(hs)}")  # fmt: skip
    rows = []
    for i in range(len(zs)):
        try:
            rows.append(f._check_row(zs[i], hs[i]))
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"row {i}: {exc}") from exc
    saved = f._t.copy()
    keys = ("fc", "cov", "y", "ll", "th", "x", "P", "xp", "Pp", "g")
    out: dict[str, list[Any]] = {k: [] for k in keys}
    try:
        for z, h in rows:
            f.predict()
            out["xp"].append(f.x)
            out["Pp"].append(f._cov_parts())
            mean, cov = f.predict_measurement(h)
            out["fc"].append(mean)
            out["cov"].append(cov)
            f.update(z, h)
            out["y"].append(f.y)
            out["ll"].append(f.log_likelihood)
            out["th"].append(f.theta)
            out["x"].append(f.x)
            out["P"].append(f._cov_parts())
            if store_gain:
                out["g"].append(f.gain)
    except BaseException:
        f._t = saved
        raise
    parts = None if f._cov_parts() is None else (out["P"], out["Pp"], f._cov_from)
    return RLSPAABatchResult(
        _frozen(out["fc"]),
        _frozen(out["cov"]),
        _frozen(out["y"]),
        _frozen(out["ll"]),
        _frozen(out["th"]),
        _frozen(out["x"]),
        _frozen(out["xp"]),
        _frozen(out["g"]) if store_gain else None,
        parts,
    )
