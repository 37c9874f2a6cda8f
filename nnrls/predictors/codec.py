"""An object tree as data: JSON for the structure, numpy arrays beside it; no code runs.

:func:`encode` walks an object's attributes (``__dict__`` and ``__slots__``) and turns
every value of an allowed type into a JSON-able node: ``None``, booleans, integers,
strings and floats as themselves (non-finite floats tagged), numpy arrays by reference to
an entry of a separate ``{key: array}`` table; lists, tuples, dicts (any keys), sets,
numpy scalars, dtypes, slices, random generators and bound methods (of allowed objects)
tagged; nested objects of the allowed classes by their qualified name. Shared
references (one array or object held twice) are kept shared. :func:`decode` rebuilds
the tree without calling any constructor, ``__setstate__`` or ``__reduce__``: objects
are made with ``object.__new__`` and their attributes set, so a file can name only
classes and functions of the allowed modules and never runs code of its own.

Allowed classes and functions: those defined in the ``nnrls`` package (but not its
exceptions), filterpy's ``KalmanFilter`` (the Kalman predictor's state) and numpy's
``linalg.inv`` (filterpy's inverse); anything else is refused, at saving with the
attribute's path and at loading with the name.

Examples
--------
>>> import numpy as np
>>> tree, arrays = encode({"a": np.arange(3.0), "b": (1, None, float("inf"))})
>>> sorted(arrays)
['a0']
>>> back = decode(tree, arrays)
>>> back["a"], back["b"]
(array([0., 1., 2.]), (1, None, inf))
"""

from __future__ import annotations

import collections
import dataclasses
import importlib
import math
import types
from typing import Any

import numpy as np

from .._validation import check_choice

__all__ = ["MAX_STORED", "CodecError", "decode", "encode", "qualified_name"]

#: The largest magnitude of a stored number (a wound-up gain may be large, but squares of
#: stored numbers stay finite).
MAX_STORED = 1e150

#: Classes and functions outside nnrls that a file may name.
EXTRA_ALLOWED = frozenset({"filterpy.kalman.kalman_filter:KalmanFilter", "numpy.linalg:inv"})
#: Array dtypes a file may hold (kinds: bool, signed, unsigned, float).
ARRAY_KINDS = "biuf"


class CodecError(ValueError):
    """A value that cannot be saved, or a stored tree that is not valid."""


def qualified_name(obj: Any) -> str:
    """``module:qualname`` of a class or function."""
    return f"{obj.__module__}:{obj.__qualname__}"


#: The packages whose modules a file may name: importing them only defines things (the
#: command line, ``nnrls.__main__``, the demo and the benchmarks run when imported).
SAFE_PACKAGES = ("nnrls.predictors", "nnrls.filters", "nnrls.features", "nnrls.gaussian",
                 "nnrls.activations", "nnrls.parameterization", "nnrls.data",
                 "nnrls.evaluation", "nnrls.training", "nnrls.training_simlpe")  # fmt: skip


def _allowed(name: str) -> bool:
    module, _, qual = name.partition(":")
    if name in EXTRA_ALLOWED:
        return True
    safe = any(module == p or module.startswith(p + ".") for p in SAFE_PACKAGES)
    return safe and bool(qual)


def _resolve(name: str, what: str) -> Any:
    if not isinstance(name, str) or not _allowed(name):
        raise CodecError(f"the file names {what} {name!r}, which is not an allowed nnrls one")
    module, _, qual = name.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in qual.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise CodecError(
            f"the file holds a {qual} (from {module}), which this nnrls does not have"
        ) from exc
    # the name must be where the object is defined: a path through a module's imports
    # ("nnrls.x:os.system", "nnrls.x:zipfile.ZipFile") reaches code that is not nnrls's
    if getattr(obj, "__module__", None) is None or qualified_name(obj) != name:
        raise CodecError(f"the file names {what} {name!r}, which is not defined there")
    if isinstance(obj, type) and issubclass(obj, BaseException):
        raise CodecError(f"the file names an exception class {name!r}")
    return obj


def _slots(cls: type) -> list[str]:
    out: list[str] = []
    for klass in cls.__mro__:
        s = klass.__dict__.get("__slots__", ())
        out += (
            [s] if isinstance(s, str) else [n for n in s if n not in ("__dict__", "__weakref__")]
        )
    return out


def encode(root: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """``(tree, arrays)`` of `root`: a JSON-able tree and the arrays it refers to.

    Raises
    ------
    CodecError
        If a value (named by its attribute path) has a type that cannot be saved.
    """
    arrays: dict[str, np.ndarray] = {}
    memo: dict[int, int] = {}
    keep: list[Any] = []  # keeps memoised objects alive, so that ids stay unique

    def shared(obj: Any) -> int | None:
        return memo.get(id(obj))

    def remember(obj: Any) -> int:
        memo[id(obj)] = len(memo)
        keep.append(obj)
        return memo[id(obj)]

    def enc(v: Any, path: str) -> Any:
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, int) and type(v) is int:
            return v
        if type(v) is float:
            return v if math.isfinite(v) else {"$": "float", "v": repr(v)}
        if isinstance(v, np.ndarray):
            ref = shared(v)
            if ref is not None:
                return {"$": "ref", "id": ref}
            if v.dtype.kind not in ARRAY_KINDS:
                raise CodecError(f"{path}: an array of dtype {v.dtype} cannot be saved")
            key = f"a{len(arrays)}"
            arrays[key] = v if v.flags.c_contiguous or v.flags.f_contiguous else v.copy()
            return {"$": "array", "id": remember(v), "key": key,
                    "dtype": v.dtype.str, "shape": list(v.shape)}  # fmt: skip
        if isinstance(v, np.generic):
            if v.dtype.kind not in ARRAY_KINDS:
                raise CodecError(f"{path}: a numpy {v.dtype} scalar cannot be saved")
            return {"$": "scalar", "dtype": v.dtype.str, "v": enc(v.item(), path)}
        if isinstance(v, np.dtype):
            return {"$": "dtype", "v": v.str}
        if type(v) is slice:
            return {"$": "slice", "v": [enc(x, path) for x in (v.start, v.stop, v.step)]}
        if isinstance(v, np.random.Generator):
            state = v.bit_generator.state
            return {"$": "rng", "state": enc(state, path + ".state")}
        if isinstance(v, tuple) and hasattr(type(v), "_fields"):
            return {"$": "namedtuple", "class": _name(type(v), path),
                    "v": [enc(x, f"{path}[{i}]") for i, x in enumerate(v)]}  # fmt: skip
        if type(v) is tuple:
            return {"$": "tuple", "v": [enc(x, f"{path}[{i}]") for i, x in enumerate(v)]}
        ref = shared(v)
        if ref is not None:
            return {"$": "ref", "id": ref}
        if type(v) in (list, set, frozenset, collections.deque):
            kind = type(v).__name__
            node: dict[str, Any] = {"$": kind, "id": remember(v)}
            node["v"] = [enc(x, f"{path}[{i}]") for i, x in enumerate(v)]
            if kind == "deque":
                node["maxlen"] = v.maxlen
            return node
        if type(v) is dict:
            node = {"$": "dict", "id": remember(v)}
            node["items"] = [
                [enc(k, f"{path} key"), enc(x, f"{path}[{k!r}]")] for k, x in v.items()
            ]
            return node
        if isinstance(v, types.MethodType):
            func = _name(v.__func__, path).partition(":")[2].rpartition(".")[2]
            return {"$": "method", "self": enc(v.__self__, path + ".__self__"), "name": func}
        if isinstance(v, type) or _is_function(v):
            return {"$": "name", "v": _name(v, path)}
        cls = type(v)
        name = _name(cls, path)
        node = {"$": "object", "id": remember(v), "class": name}
        attrs = getattr(v, "__dict__", None)
        if attrs is None and not _slots(cls):
            raise CodecError(f"{path}: a {cls.__qualname__} has no attributes to save")
        node["dict"] = {k: enc(x, f"{path}.{k}") for k, x in (attrs or {}).items()}
        node["slots"] = {
            s: enc(getattr(v, s), f"{path}.{s}") for s in _slots(cls) if hasattr(v, s)
        }
        return node

    tree = enc(root, type(root).__name__)
    return tree, arrays


def _is_function(v: Any) -> bool:
    """A plain, built-in or numpy function, or a numba dispatcher (saved by name)."""
    if isinstance(v, (types.FunctionType, types.BuiltinFunctionType)):
        return True
    return type(v).__name__ == "_ArrayFunctionDispatcher" or hasattr(v, "py_func")


def _name(obj: Any, path: str) -> str:
    try:
        name = qualified_name(obj)
    except AttributeError:
        raise CodecError(f"{path}: a {type(obj).__qualname__} cannot be saved") from None
    if not _allowed(name) or "<locals>" in name:
        raise CodecError(
            f"{path}: a {name} cannot be saved (only nnrls classes and functions, "
            "numpy arrays and plain values)"
        )
    return name


def decode(tree: Any, arrays: dict[str, np.ndarray]) -> Any:
    """The object tree of :func:`encode`'s `tree` and `arrays`, validated as it is built.

    Raises
    ------
    CodecError
        On an unknown tag or class, an array whose dtype or shape differs from the
        tree's, a float array with an infinite value, or any magnitude above
        :data:`MAX_STORED` (which no fitted predictor holds).
    """
    memo: dict[int, Any] = {}

    def number(v: Any) -> Any:
        if isinstance(v, float) and abs(v) > MAX_STORED:
            raise CodecError(f"the file holds a number of magnitude {abs(v):.3g}")
        return v

    def dec(n: Any) -> Any:
        if n is None or isinstance(n, (bool, str, int, float)):
            return number(n)
        if isinstance(n, list):
            raise CodecError("the file holds an untagged list")
        if not isinstance(n, dict) or not isinstance(n.get("$"), str):
            raise CodecError(f"the file holds an untagged node {type(n).__name__}")
        tag = n["$"]
        if tag == "float":
            if n.get("v") not in ("nan", "inf", "-inf"):
                raise CodecError(f"bad float {n.get('v')!r}")
            return float(n["v"])
        if tag == "ref":
            if n.get("id") not in memo:
                raise CodecError(f"a reference to an unknown object {n.get('id')!r}")
            return memo[n["id"]]
        if tag == "array":
            return _array(n, arrays, memo)
        if tag == "scalar":
            dt = _dtype(n.get("dtype"))
            return dt.type(dec(n.get("v")))
        if tag == "dtype":
            return _dtype(n.get("v"))
        if tag == "slice":
            bounds = [dec(x) for x in _items(n)]
            if len(bounds) != 3 or not all(b is None or type(b) is int for b in bounds):
                raise CodecError("a slice whose bounds are not three integers or None")
            return slice(*bounds)
        if tag == "rng":
            state = dec(n.get("state"))
            if not isinstance(state, dict) or state.get("bit_generator") != "PCG64":
                raise CodecError("a random generator other than PCG64")
            bg = np.random.PCG64()
            try:
                bg.state = state  # type: ignore[assignment]
            except (TypeError, ValueError, KeyError) as exc:
                raise CodecError(f"a bad random generator state: {exc}") from exc
            return np.random.Generator(bg)
        if tag in ("tuple", "namedtuple"):
            items = [dec(x) for x in _items(n)]
            if tag == "tuple":
                return tuple(items)
            cls = _resolve(n.get("class", ""), "a class")
            if not (isinstance(cls, type) and issubclass(cls, tuple) and hasattr(cls, "_fields")):
                raise CodecError(f"{n.get('class')!r} is not a named tuple")  # never called
            try:
                return cls(*items)
            except TypeError as exc:
                raise CodecError(f"a {cls.__qualname__} of the wrong length: {exc}") from exc
        if tag in ("list", "set", "frozenset", "deque"):
            if tag == "list":
                out: Any = memo.setdefault(_id(n), [])
                out.extend(dec(x) for x in _items(n))
                return out
            items = [dec(x) for x in _items(n)]
            made: Any = {"set": set, "frozenset": frozenset}.get(tag)
            obj = made(items) if made else collections.deque(items, n.get("maxlen"))
            memo[_id(n)] = obj
            return obj
        if tag == "dict":
            d: dict[Any, Any] = memo.setdefault(_id(n), {})
            for pair in _items(n, "items"):
                if not isinstance(pair, list) or len(pair) != 2:
                    raise CodecError("a dict item that is not a pair")
                d[dec(pair[0])] = dec(pair[1])
            return d
        if tag == "method":
            owner = dec(n.get("self"))
            fname = n.get("name")
            func = getattr(type(owner), fname, None) if isinstance(fname, str) else None
            if not isinstance(func, types.FunctionType) or not _allowed(qualified_name(func)):
                raise CodecError(f"a method {fname!r} that {type(owner).__qualname__} lacks")
            return types.MethodType(func, owner)
        if tag == "name":  # a class, or one of the few functions a model holds
            obj = _resolve(n.get("v", ""), "a function")
            if not isinstance(obj, type) and n.get("v") not in EXTRA_ALLOWED:
                raise CodecError(
                    f"the file names the function {n.get('v')!r}, which a model "
                    "may not hold (a function in an attribute would be called)"
                )
            return obj
        if tag == "object":
            cls = _resolve(n.get("class", ""), "a class")
            if not isinstance(cls, type):
                raise CodecError(f"{n.get('class')!r} is not a class")
            obj = object.__new__(cls)
            memo[_id(n)] = obj
            attrs, slots = n.get("dict", {}), n.get("slots", {})
            if not isinstance(attrs, dict) or not isinstance(slots, dict):
                raise CodecError("an object whose attributes are not a mapping")
            if attrs and not hasattr(obj, "__dict__"):
                raise CodecError(f"{cls.__qualname__} takes no attributes of its own")
            own: Any = cls.__setattr__  # a class that checks the kinds of its attributes
            checked = own is not object.__setattr__ and not dataclasses.is_dataclass(cls)
            for k, x in attrs.items():
                if checked and isinstance(k, str):
                    try:
                        setattr(obj, k, dec(x))
                    except (TypeError, ValueError) as exc:
                        raise CodecError(f"{cls.__qualname__}: {exc}") from exc
                else:
                    obj.__dict__[k] = dec(x)
            allowed = set(_slots(cls))
            renamed: dict[str, str] = getattr(cls, "_renamed_slots", {})  # older files' names
            for k, x in slots.items():
                k = renamed.get(k, k)
                if k not in allowed:
                    raise CodecError(f"{cls.__qualname__} has no slot {k!r}")
                object.__setattr__(obj, k, dec(x))
            for k, allowed in getattr(cls, "_choices", {}).items():
                try:  # an option outside its class's choices (an edited file)
                    check_choice(k, obj.__dict__.get(k), allowed)
                except ValueError as exc:
                    raise CodecError(f"{cls.__qualname__}: {exc}") from exc
            check = getattr(cls, "__post_init__", None)
            if dataclasses.is_dataclass(cls) and check is not None:
                try:  # a dataclass checks its fields as when it was built
                    check(obj)
                except (TypeError, ValueError) as exc:
                    raise CodecError(f"{cls.__qualname__}: {exc}") from exc
            return obj
        raise CodecError(f"an unknown tag {tag!r}")

    try:
        return dec(tree)
    except RecursionError as exc:
        raise CodecError("the file's object tree nests too deeply") from exc
    except (TypeError, OverflowError) as exc:  # an unhashable key, a huge seed state, ...
        raise CodecError(f"a malformed part ({exc})") from exc


def _id(n: dict[str, Any]) -> int:
    i = n.get("id")
    if not isinstance(i, int) or isinstance(i, bool):
        raise CodecError("a node without an id")
    return i


def _items(n: dict[str, Any], key: str = "v") -> list[Any]:
    v = n.get(key)
    if not isinstance(v, list):
        raise CodecError(f"a {n['$']} without its items")
    return v


def _dtype(text: Any) -> np.dtype[Any]:
    try:
        dt = np.dtype(text)
    except TypeError as exc:
        raise CodecError(f"a bad dtype {text!r}") from exc
    if dt.kind not in ARRAY_KINDS or dt.hasobject:
        raise CodecError(f"a dtype {dt} (only bool, integer and float)")
    out: np.dtype[Any] = dt
    return out


def _array(n: dict[str, Any], arrays: dict[str, np.ndarray], memo: dict[int, Any]) -> Any:
    key = n.get("key")
    if not isinstance(key, str) or key not in arrays:
        raise CodecError(f"a reference to a missing array {key!r}")
    a = arrays[key]
    dt = _dtype(n.get("dtype"))
    if a.dtype != dt or list(a.shape) != n.get("shape"):
        raise CodecError(
            f"array {key} is {a.dtype} of shape {list(a.shape)}, the file says {dt} of "
            f"shape {n.get('shape')}"
        )
    if a.dtype.kind == "f" and a.size:
        if np.isinf(a).any():
            raise CodecError(f"array {key} holds an infinite value")
        big = np.nanmax(np.abs(a)) if not np.isnan(a).all() else 0.0
        if big > MAX_STORED:
            raise CodecError(f"array {key} holds a value of magnitude {big:.3g}")
    memo[_id(n)] = a
    return a
