"""Refused calls change nothing: a snapshot of what a call may change, restored on error.

Every predictor call that changes state (:meth:`~nnrls.predictors.Predictor.observe`,
``adapt``, ``start``, ``run_trial``, ``fit``, a composite's ``forecast``, a whole-body
``run_trial``) first validates its arguments, then runs under :func:`guarded`: a
:class:`Snapshot` of the object (and of everything it owns: experts, inner filters,
counters, buffers, accumulators, random generators) is taken, and if the call raises,
the object is put back exactly as it was. The snapshot copies only what a step can
change, so that it costs little next to the step:

- numbers, strings, read-only arrays, frozen dataclasses, named tuples and networks
  (:class:`~nnrls.features.FeatureMap`, which no step changes) are kept by reference;
- writeable arrays are copied; lists, dicts, deques and tuples are copied element by
  element (sharing is kept: an array held twice is copied once);
- other objects (filters, experts, calibrators) are saved attribute by attribute and
  restored in place, so that their identity is kept;
- the lists a step only appends to (a class's ``_growing``, e.g. the trial's history)
  are saved by their length in a step snapshot (``full=False``) and truncated back.

Guards nest: a call made while an object is already guarded (a composite's expert
stepped by the composite) takes no second snapshot of it.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import threading
from collections import deque
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

from ..features import FeatureMap

__all__ = ["Snapshot", "guarded", "is_guarded"]

F = TypeVar("F", bound=Callable[..., Any])

#: Types whose values never change in place (kept by reference, tested first).
_ATOMS: frozenset[type] = frozenset(
    {type(None), bool, int, float, complex, str, bytes, range, slice, np.float64, np.int64}
)
_LOCAL = threading.local()


def _guarded_ids() -> dict[int, int]:
    ids: dict[int, int] | None = getattr(_LOCAL, "ids", None)
    if ids is None:
        ids = {}
        _LOCAL.ids = ids
    return ids


def _shared(value: Any) -> bool:
    """Values a step never changes in place (kept by reference)."""
    if type(value) in _ATOMS or isinstance(value, np.generic | np.dtype | FeatureMap | type):
        return True
    if isinstance(value, np.ndarray):
        return not value.flags.writeable
    if isinstance(value, tuple):
        # a named tuple is a state, replaced by a step, never changed in place
        return hasattr(value, "_fields") or all(type(v) in _ATOMS for v in value)
    if callable(value):  # functions, bound methods, numpy's dispatchers
        return True
    params = getattr(type(value), "__dataclass_params__", None)
    return bool(dataclasses.is_dataclass(value) and params is not None and params.frozen)


@functools.cache
def _replacing() -> tuple[type, ...]:
    """The filters whose steps replace their arrays and never change one in place (their
    states are immutable): their attributes are saved by reference."""
    from filterpy.kalman import KalmanFilter

    from ..filters import LinearRLSPAAFilter, MEKFFilter, RLSPAAFilter

    return (RLSPAAFilter, LinearRLSPAAFilter, MEKFFilter, KalmanFilter)


class _Saved:
    """One saved value; :meth:`restore` gives the value back (once per snapshot)."""

    __slots__ = ("done", "result")

    def __init__(self) -> None:
        self.done = False
        self.result: Any = None

    def restore(self) -> Any:
        if not self.done:
            self.done = True
            self.result = self._restore()
        return self.result

    def _restore(self) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError


class _Object(_Saved):
    """One object's saved attributes, restored in place (its identity kept)."""

    __slots__ = ("attrs", "lengths", "obj", "slots")

    def __init__(self, obj: Any) -> None:
        super().__init__()
        self.obj = obj
        self.attrs: dict[str, Any] | None = None
        self.lengths: dict[str, tuple[list[Any], int]] = {}
        self.slots: dict[str, Any] = {}

    def fill(self, snap: Snapshot) -> None:
        obj = self.obj
        save = snap.save
        if isinstance(obj, _replacing()):  # arrays replaced, never changed in place
            save = snap.save_shallow
        d = getattr(obj, "__dict__", None)
        if d is not None:
            growing: tuple[str, ...] = () if snap.full else getattr(obj, "_growing", ())
            for name in growing:
                if isinstance(d.get(name), list):
                    self.lengths[name] = (d[name], len(d[name]))
            atoms, skip = _ATOMS, self.lengths
            self.attrs = {
                k: None if k in skip else v if type(v) in atoms else save(v) for k, v in d.items()
            }
        for c in type(obj).__mro__:
            for n in getattr(c, "__slots__", ()):
                if n not in ("__dict__", "__weakref__") and hasattr(obj, n):
                    self.slots[n] = save(getattr(obj, n))

    def _restore(self) -> Any:
        obj = self.obj
        self.result = obj  # a cycle back to the object finds it
        self.done = True
        if self.attrs is not None:
            for lst, n in self.lengths.values():
                del lst[n:]
            lengths = self.lengths
            values = {
                k: lengths[k][0] if k in lengths else _restore(v) for k, v in self.attrs.items()
            }
            d = obj.__dict__
            d.clear()  # the same keys in the same order: the object pickles as before
            d.update(values)
        for slot, v in self.slots.items():
            object.__setattr__(obj, slot, _restore(v))
        return obj


class _Container(_Saved):
    """A saved list, dict, deque or tuple (a new container of restored values)."""

    __slots__ = ("items", "kind", "maxlen")

    def __init__(self, kind: type, items: Any, maxlen: int | None = None) -> None:
        super().__init__()
        self.kind, self.items, self.maxlen = kind, items, maxlen

    def _restore(self) -> Any:
        if self.kind is dict:
            return {k: _restore(v) for k, v in self.items}
        values = [_restore(v) for v in self.items]
        if self.kind is deque:
            return deque(values, maxlen=self.maxlen)
        if self.kind is tuple:
            return tuple(values)
        return values


class _Copied(_Saved):
    """A value copied whole (an array, a random generator): the copy is restored."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        super().__init__()
        self.value = value

    def _restore(self) -> Any:
        return self.value


def _restore(saved: Any) -> Any:
    return saved.restore() if isinstance(saved, _Saved) else saved


class Snapshot:
    """What a call may change in `obj` (see the module); :meth:`restore` puts it back.

    Parameters
    ----------
    obj : object
        A predictor (or any object whose state lives in its attributes).
    full : bool, default False
        Copy the growing lists too (a call that may replace them: ``start``,
        ``run_trial``); a step snapshot saves them by length.

    Examples
    --------
    >>> from nnrls.predictors import ConstantVelocityPredictor
    >>> p = ConstantVelocityPredictor(cov=1e-4)
    >>> p.start(1)
    >>> snap = Snapshot(p)
    >>> p.observe([0.0, 0.0, 1.0])
    >>> snap.restore()
    >>> p.k
    -1
    """

    def __init__(self, obj: Any, *, full: bool = False) -> None:
        self.full = full
        self._memo: dict[int, Any] = {}
        self._keep: list[Any] = []  # the saved originals stay alive (their ids stable)
        self._objects: list[_Object] = []
        self._root = self.save(obj)

    def save(self, value: Any) -> Any:
        """The saved form of `value` (the value itself when it is shared)."""
        key = id(value)
        if key in self._memo:
            return self._memo[key]
        out: Any
        if type(value) is np.ndarray and value.flags.writeable:
            out = _Copied(value.copy())
        elif _shared(value):
            return value
        elif isinstance(value, list | tuple | deque):
            kind = type(value) if type(value) in (list, tuple, deque) else list
            maxlen = value.maxlen if isinstance(value, deque) else None
            out = _Container(kind, [self.save(v) for v in value], maxlen)
        elif isinstance(value, dict):
            out = _Container(dict, [(k, self.save(v)) for k, v in value.items()])
        elif isinstance(value, set):
            out = _Copied(set(value))
        elif isinstance(value, np.random.Generator) or (
            hasattr(value, "__deepcopy__") and not hasattr(value, "__dict__")
        ):
            out = _Copied(copy.deepcopy(value))
        elif hasattr(value, "__dict__") or getattr(type(value), "__slots__", None):
            obj = _Object(value)
            self._memo[key] = obj  # before its attributes: a cycle finds it
            self._keep.append(value)
            self._objects.append(obj)
            obj.fill(self)
            return obj
        else:
            out = _Copied(copy.deepcopy(value))
        self._memo[key] = out
        self._keep.append(value)
        return out

    def save_shallow(self, value: Any) -> Any:
        """:meth:`save` for an attribute of a filter that replaces its arrays (an array
        is kept by reference)."""
        if type(value) is np.ndarray:
            return value
        return self.save(value)

    def value(self) -> Any:
        """The restored value of the root (a dict snapshot: a new dict of the values)."""
        return _restore(self._root)

    def covers(self) -> list[int]:
        """The ids of the objects restored in place (guarded by this snapshot)."""
        return [id(o.obj) for o in self._objects]

    def restore(self) -> None:
        """Put the object back as it was when the snapshot was taken (once)."""
        _restore(self._root)


def is_guarded(obj: Any) -> bool:
    """Whether `obj` is inside a guarded call already (its state will be restored)."""
    return id(obj) in _guarded_ids()


def guarded(*, full: bool = False) -> Callable[[F], F]:
    """Decorate a method so that, if it raises, its object is restored (a
    :class:`Snapshot` taken before the call; ``full`` for a call that replaces the
    growing lists). A method called on an object already guarded runs as it is."""

    def decorate(method: F) -> F:
        @functools.wraps(method)
        def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
            ids = _guarded_ids()
            if id(self) in ids:
                return method(self, *args, **kwargs)
            snap = Snapshot(self, full=full)
            covered = snap.covers()
            for i in covered:
                ids[i] = ids.get(i, 0) + 1
            try:
                return method(self, *args, **kwargs)
            except BaseException:
                snap.restore()
                raise
            finally:
                for i in covered:
                    n = ids.pop(i) - 1
                    if n:
                        ids[i] = n

        wrapper.__guarded__ = True  # type: ignore[attr-defined]
        return cast(F, wrapper)

    return decorate
