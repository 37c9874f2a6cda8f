"""A fitted predictor in one versioned file of data: :meth:`Predictor.save` and
:func:`load_predictor`.

The file is an npz (a zip archive of ``.npy`` arrays, which :func:`numpy.load` opens
without pickles) with two JSON members: ``header.json`` (the format and its version, the
package version that wrote it, the predictor's class, name, N and M, its label table,
the SHA-256 of the contents and free-form metadata such as the selected settings) and
``state.json``, the predictor's attributes as a tree of plain values
(:mod:`nnrls.predictors.codec`) whose arrays are the ``.npy`` members. Everything a
predictor holds is saved: its network, preprocessing, settings, noise levels,
calibration, label table and, when saved after a run, its adapted state, so that loading
it and carrying on gives bit for bit what the saved object would have given.

Loading runs no code from the file: it names only nnrls classes, which are rebuilt
without calling any constructor, and every array's dtype, shape and finiteness is
checked; a copy of the loaded predictor then forecasts a short straight path, so that a
file whose parts do not fit together is refused with the reason rather than failing
later. A file of a newer format version is refused with the remedy (a newer nnrls).

Files of format 1 (nnrls 0.1.0 before this format) hold a pickle, which runs code when
read: they are refused by default; ``load_predictor(path, allow_pickle=True)`` reads one
that you trust (it runs whatever the file holds), so that you can save it again in this
format.

Examples
--------
>>> import tempfile, pathlib
>>> from nnrls.predictors import KalmanPredictor
>>> pred = KalmanPredictor("cv", q=1e-4, r=1e-4)
>>> with tempfile.TemporaryDirectory() as tmp:
...     path = pred.save(pathlib.Path(tmp) / "kf.npz")
...     back = load_predictor(path)
...     keys = sorted(np.load(path).files)[:2]
>>> type(back).__name__, back.horizon, keys
('KalmanPredictor', 3, ['header.json', 'state.json'])
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import inspect
import io
import json
import os
import warnings
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..data.windows import MAX_FRAMES
from .codec import CodecError, decode, encode, qualified_name

if TYPE_CHECKING:  # pragma: no cover
    from .base import Predictor

__all__ = ["FORMAT", "FORMAT_VERSION", "load_predictor", "read_header", "save_predictor"]

#: The file format written.
FORMAT = "nnrls-predictor"
#: Its version: files of a higher version are refused, of version 1 (pickles) read only
#: with ``allow_pickle=True``.
FORMAT_VERSION = 2
_LEGACY = "nnrls-predictor-1"


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nnrls")
    except PackageNotFoundError:  # pragma: no cover - an uninstalled source tree
        return "0+unknown"


def _digest(state: bytes, members: dict[str, bytes]) -> str:
    h = hashlib.sha256(state)
    for key in sorted(members):
        h.update(key.encode())
        h.update(members[key])
    return h.hexdigest()


def save_predictor(pred: Predictor, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write `pred` to `path` (atomically: a failed save leaves no file); returns the path.

    Raises
    ------
    TypeError
        If `pred` is not a predictor, or holds a value that cannot be saved as data
        (the message names the attribute).
    """
    from .base import Predictor

    if not isinstance(pred, Predictor):
        raise TypeError(f"pred must be a Predictor, got {type(pred).__name__}")
    try:  # a file that loading would refuse is not written (an unfitted predictor, say)
        _check_runs(copy.deepcopy(pred), Path(path))
    except ValueError as exc:
        raise ValueError(
            f"cannot save this {type(pred).__name__}: it cannot forecast yet (fit it first): "
            f"{exc.__cause__ or exc}"
        ) from exc
    try:
        tree, arrays = encode(pred)
        meta_json = json.loads(json.dumps(dict(meta or {}), default=str))
    except CodecError as exc:
        raise TypeError(f"cannot save this predictor as data: {exc}") from exc
    state = json.dumps(tree, separators=(",", ":")).encode()
    members = {}
    for key, a in arrays.items():
        buf = io.BytesIO()
        np.lib.format.write_array(buf, a, allow_pickle=False)
        members[f"{key}.npy"] = buf.getvalue()
    labels = getattr(pred, "labels", None)
    header = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "nnrls_version": _version(),
        "class": qualified_name(type(pred)),
        "name": pred.name,
        "n_past": pred.n_past,
        "horizon": pred.horizon,
        "labels": None if labels is None else {str(k): v for k, v in labels.items()},
        "sha256": _digest(state, members),
        "meta": meta_json,
    }
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("header.json", json.dumps(header, indent=1))
            z.writestr("state.json", state)
            for name, data in members.items():
                z.writestr(name, data)
        tmp.replace(p)
    finally:
        tmp.unlink(missing_ok=True)
    return p


def _open(p: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(p)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"no such model file: {p}") from exc
    except IsADirectoryError as exc:
        raise ValueError(f"{p} is a folder, not a model file") from exc
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(
            f"{p} is not an nnrls model file (not an npz archive); give a file written by "
            "`nnrls train --out` or Predictor.save"
        ) from exc


def read_header(path: str | Path) -> dict[str, Any]:
    """The header of a predictor file (nothing else is read; no predictor is built).

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    ValueError
        If the file is not an nnrls model file, or its header is malformed or of a
        newer format version (the message gives the remedy).
    """
    p = Path(path)
    with _open(p) as z:
        try:
            header = json.loads(z.read("header.json"))
        except KeyError:
            raise ValueError(f"{p} is not an nnrls model file (no header.json)") from None
        except (ValueError, UnicodeDecodeError, zipfile.BadZipFile, OSError) as exc:
            raise ValueError(f"{p}: the model file's header is not readable JSON ({exc})") from exc
    if not isinstance(header, dict):
        raise ValueError(f"{p}: the model file's header is not a JSON object")
    if header.get("format") == _LEGACY:
        return header
    if header.get("format") != FORMAT:
        raise ValueError(
            f"{p} is not an nnrls model file (format {header.get('format')!r}, "
            f"expected {FORMAT!r})"
        )
    v = header.get("format_version")
    if isinstance(v, bool) or not isinstance(v, int) or v < 2:
        raise ValueError(f"{p}: the model file's format_version is malformed ({v!r})")
    if v > FORMAT_VERSION:
        raise ValueError(
            f"{p} is a model of format version {v}, written by nnrls "
            f"{header.get('nnrls_version')}; this nnrls ({_version()}) reads versions up to "
            f"{FORMAT_VERSION}: upgrade nnrls (pip install -U nnrls)"
        )
    for key, kind in (("class", str), ("name", str), ("n_past", int), ("horizon", int),
                      ("sha256", str), ("meta", dict)):  # fmt: skip
        if not isinstance(header.get(key), kind) or isinstance(header.get(key), bool):
            raise ValueError(f"{p}: the model file's header has no valid {key!r}")
    return header


def load_predictor(path: str | Path, *, allow_pickle: bool = False) -> Predictor:
    """The predictor saved in `path` by :meth:`Predictor.save`, checked (see the module).

    Parameters
    ----------
    path : str or Path
        A model file.
    allow_pickle : bool
        Read a model file of format 1 (a pickle). **This runs whatever code the file
        holds**: use it only on a file you trust, once, and save the predictor again
        (``pred.save(path)``) in the current format, which holds data only.

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    ValueError
        If the file is not a valid model file, is of a newer format, names a class this
        nnrls does not have, holds arrays of the wrong dtype, shape or magnitude, or does
        not forecast; or is a pickle and `allow_pickle` is False.
    """
    from .base import Predictor

    p = Path(path)
    header = read_header(p)
    if header.get("format") == _LEGACY:
        return _load_pickle(p, header, allow_pickle)
    with _open(p) as z:
        try:
            state = z.read("state.json")
            members = {n: z.read(n) for n in z.namelist() if n.endswith(".npy")}
        except (KeyError, zipfile.BadZipFile, OSError) as exc:
            raise ValueError(f"{p}: the model file is damaged ({exc})") from exc
    if _digest(state, members) != header["sha256"]:
        raise ValueError(f"{p}: the model's checksum does not match (a damaged file)")
    try:
        arrays = {
            n[:-4]: np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
            for n, data in members.items()
        }
        pred = decode(json.loads(state), arrays)
    except RecursionError:
        raise ValueError(f"{p}: its state.json nests too deeply (an edited file)") from None
    except (CodecError, ValueError, UnicodeDecodeError) as exc:
        written = header.get("nnrls_version")
        by = "" if written == _version() else f" (written by nnrls {written})"
        raise ValueError(f"{p} cannot be read by nnrls {_version()}{by}: {exc}") from exc
    if not isinstance(pred, Predictor) or qualified_name(type(pred)) != header["class"]:
        raise ValueError(f"{p} does not hold the predictor its header names")
    if (pred.n_past, pred.horizon) != (header["n_past"], header["horizon"]):
        raise ValueError(f"{p}: N and M of the predictor differ from its header's")
    leads = list(pred.leads) if isinstance(pred.leads, tuple) else None
    if (
        not leads
        or not all(type(h) is int and h >= 1 for h in leads)
        or leads != sorted(set(leads))
    ):
        raise ValueError(f"{p}: the lead times {pred.leads!r} are not increasing frames >= 1")
    label = getattr(pred, "_label", 0)
    if type(label) is not int or abs(label) > 10**6:
        raise ValueError(f"{p}: the predictor's current label {label!r} is not a label")
    labels = getattr(pred, "labels", None)
    if header.get("name", pred.name) != pred.name:
        raise ValueError(
            f"{p}: the header names {header.get('name')!r}, the file holds {pred.name!r}"
        )
    fallback = getattr(pred, "fallback_label", None)
    if fallback is not None and (labels is None or fallback not in labels):
        raise ValueError(f"{p}: the fallback label {fallback!r} is not in the label table")
    if header.get("labels") != (
        None if labels is None else {str(k): v for k, v in labels.items()}
    ):
        raise ValueError(f"{p}: the header's label table differs from the predictor's (edited)")
    _check_options(pred, p)  # the options as when the objects were made
    _check_filters(pred, p)  # derived constants are recomputed, not read
    _check_runs(copy.deepcopy(pred), p)
    return pred


def _check_options(pred: Any, p: Path) -> None:
    """Every predictor (and calibrator) the file holds is made again from its options, as
    its constructor checks them: an option edited outside its range (a noise q = 0, a
    step size gamma = -1) is refused, as it would be when the object was made."""
    from .base import Predictor
    from .body import BodyPredictor
    from .conformal import ConformalCalibrator

    for obj in reversed(list(model_parts(pred))):  # parts first: the edited one is named
        if isinstance(obj, Predictor | BodyPredictor | ConformalCalibrator):
            _remake(obj, p)
        if isinstance(obj, ConformalCalibrator):  # its windows, before any compiled round
            try:
                obj.check_state()
            except (TypeError, ValueError, AttributeError) as exc:
                raise ValueError(f"{p}: its calibrator's state is not valid: {exc}") from exc


def _remake(obj: Any, p: Path) -> None:
    cls = type(obj)
    kwargs: dict[str, Any] = {}
    for name, par in inspect.signature(cls.__init__).parameters.items():
        if name == "self" or par.kind in (par.VAR_POSITIONAL, par.VAR_KEYWORD):
            continue
        if name in vars(obj) or isinstance(getattr(cls, name, None), property):
            kwargs[name] = getattr(obj, name)
        elif par.default is par.empty:
            return  # an option the object does not keep under its name: nothing to check
    if "horizon" in kwargs and isinstance(getattr(obj, "leads", None), tuple):
        kwargs["horizon"] = obj.leads  # the lead times (the attribute horizon is the last)
    fps = getattr(obj, "fitted_fps", None)
    if fps is not None and not (type(fps) is float and 1e-3 <= fps <= 1e6):
        raise ValueError(f"{p}: {cls.__name__}.fitted_fps is {fps!r} (an edited file)")
    for name in ("n_past", "min_history"):  # set after construction by some classes
        value = getattr(obj, name, None)
        if value is not None and not (type(value) is int and 1 <= value <= MAX_FRAMES):
            raise ValueError(f"{p}: {cls.__name__}.{name} is {value!r} (an edited file)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fresh = cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{p}: an option of its {cls.__name__} is not valid: {exc}") from exc
    for name in getattr(cls, "_positive", ()):  # fitted from data: finite and above 0
        v: Any = getattr(obj, name, None)
        if v is None:
            continue
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            arr = np.array([np.nan])
        if isinstance(v, bool) or arr.size == 0 or not (np.isfinite(arr) & (arr > 0)).all():
            raise ValueError(f"{p}: {cls.__name__}.{name} is {v!r} (an edited file)")
    for name in ("horizon", "leads"):  # the lead times, as the options make them
        a_, b_ = vars(obj).get(name), vars(fresh).get(name)
        if b_ is not None and (type(a_) is not type(b_) or a_ != b_):
            raise ValueError(f"{p}: {cls.__name__}.{name} does not follow from its lead times")
    for name in getattr(cls, "_derived", ()):  # what follows from the options, as made
        a: Any = getattr(obj, name, None)
        b: Any = getattr(fresh, name, None)
        if type(a) is not type(b) or not np.array_equal(a, b):
            raise ValueError(f"{p}: {cls.__name__}.{name} does not follow from its options")


def model_parts(obj: Any, depth: int = 0, seen: set[int] | None = None) -> Iterator[Any]:
    """`obj` and every object it holds (through dicts, lists, tuples and the attributes
    of nnrls objects; a filter's own parts are not entered), each once."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 8:
        return
    seen.add(id(obj))
    yield obj
    if hasattr(obj, "load_state_dict") and hasattr(obj, "state_dict"):
        return  # a filter: checked as a whole
    if isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, list | tuple):
        children = list(obj)
    elif type(obj).__module__.startswith("nnrls") and not dataclasses.is_dataclass(obj):
        children = list(getattr(obj, "__dict__", {}).values())
    else:
        return
    for child in children:
        yield from model_parts(child, depth + 1, seen)


def _check_filters(pred: Any, p: Path) -> None:
    """Every filter the predictor holds (experts' included) passes its own state check:
    its state goes through ``load_state_dict`` (finite, definite, shapes; a NaN in a
    gain or a noise is refused there, the codec lets NaN through for missing values),
    which also rebuilds what follows from the state (the constants of a step)."""
    for obj in model_parts(pred):
        if not (hasattr(obj, "load_state_dict") and hasattr(obj, "state_dict")):
            continue
        read = getattr(obj, "_c", None)  # the step's constants as the file has them
        try:
            obj.load_state_dict(obj.state_dict())
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: a filter of the model fails its state check: {exc}") from exc
        made = getattr(obj, "_c", None)
        if dataclasses.is_dataclass(read) and not _same_fields(read, made):
            raise ValueError(f"{p}: a filter's constants do not follow from its state (edited)")


def _same_fields(a: Any, b: Any) -> bool:
    """Whether two dataclass instances hold equal fields (arrays equal, no NaN)."""
    for f in dataclasses.fields(a):
        x: Any = getattr(a, f.name)
        y: Any = getattr(b, f.name, None)
        same = np.array_equal(x, y) if isinstance(x, np.ndarray) else bool(x == y)
        if not same:
            return False
    return True


def _check_runs(twin: Predictor, p: Path) -> None:
    """Forecast a straight path with `twin` (a copy): its parts must fit together."""
    labels = getattr(twin, "labels", None)
    label = next(iter(labels)) if labels else 1
    M, L = twin.horizon, twin.n_leads
    n = max(twin.n_past, twin.min_history or 0) + M + 2
    path = np.outer(np.arange(n), [0.01, 0.005, 0.0]) + np.array([0.3, 0.2, 1.0])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = twin.run_trial(path, label)
    except (OSError, ImportError, MemoryError) as exc:  # the machine's, not the file's
        raise RuntimeError(_not_runnable(p, exc)) from exc
    except Exception as exc:  # any other failure means a file whose parts do not fit
        if type(exc).__module__.split(".")[0] == "numba":  # the compiler or its cache
            raise RuntimeError(_not_runnable(p, exc)) from exc
        raise ValueError(
            f"{p} holds a predictor that cannot forecast ({type(exc).__name__}: {exc}); "
            "the file is damaged or was edited"
        ) from exc
    ok = res.means.shape[1:] == (3 * L,) and res.covs.shape[1:] == (3 * L, 3 * L)
    ok = ok and len(res) > 0 and bool(np.isfinite(res.means).all() and np.isfinite(res.covs).all())
    if ok:  # covariances: positive semi-definite and of sane size (a metre is 1)
        C = 0.5 * (res.covs + res.covs.transpose(0, 2, 1))
        scale = np.abs(C).max(axis=(1, 2), keepdims=True) + 1e-300
        low = np.linalg.eigvalsh(C / scale).min(axis=1)
        ok = bool((low >= -1e-9).all() and scale.max() <= 1e30)
    if not ok:
        raise ValueError(
            f"{p} holds a predictor whose forecasts are not valid (not finite, or a "
            "covariance that is not positive semi-definite): the file was edited or damaged"
        )


def _not_runnable(p: Path, exc: BaseException) -> str:
    return (
        f"{p} was read, but this installation could not run its predictor "
        f"({type(exc).__name__}: {exc}); the file is not at fault. If the compiled backend "
        "failed, set NUMBA_CACHE_DIR to a folder you can write"
    )


def _load_pickle(p: Path, header: dict[str, Any], allow_pickle: bool) -> Predictor:
    import pickle

    from .base import Predictor

    if not allow_pickle:
        raise ValueError(
            f"{p} is an old nnrls model file (format 1, a pickle): reading it runs any code "
            "it holds, so it is refused. If you trust where it came from, read it once with "
            "nnrls.predictors.load_predictor(path, allow_pickle=True) and save it again "
            "with .save(path)"
        )
    with _open(p) as z:
        try:
            payload = z.read("predictor.pkl")
        except KeyError:
            raise ValueError(f"{p}: the old model file has no predictor.pkl") from None
    if hashlib.sha256(payload).hexdigest() != header.get("sha256"):
        raise ValueError(f"{p}: the predictor's checksum does not match (a damaged file)")
    try:
        pred = pickle.loads(payload)  # allow_pickle: documented as running the file's code
    except Exception as exc:
        raise ValueError(
            f"{p} was written by nnrls {header.get('nnrls_version')} and cannot be read by "
            f"nnrls {_version()}: {type(exc).__name__}"
        ) from exc
    if not isinstance(pred, Predictor):
        raise ValueError(f"{p} does not hold a predictor ({type(pred).__name__})")
    return pred
