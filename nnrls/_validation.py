"""Argument checks shared by the package.

Every check raises :class:`ValueError` (bad value or shape) or :class:`TypeError` (wrong
kind of object) with a message that names the argument and the expected value, so that a
caller can fix the call without reading the source. Nothing here mutates its input.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]

#: The largest magnitude accepted for a measurement, feature or position: every product
#: of up to ten such numbers stays finite in float64, so a value that passes cannot
#: overflow a filter or predictor step (covariances are fourth powers of positions). No
#: physical quantity in metres or seconds comes near it.
MAX_MAGNITUDE = 1e30

__all__ = [
    "F0_MIN",
    "MAX_MAGNITUDE",
    "FloatArray",
    "as_covariance",
    "as_finite_array",
    "as_finite_vector",
    "as_parameter",
    "as_positions",
    "as_positive_definite",
    "check_int",
    "check_magnitude",
    "check_memory",
    "check_range",
    "reject_bool",
    "reject_complex",
    "reject_non_real",
]


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def reject_complex(name: str, value: Any) -> None:
    """Raise TypeError if `value` holds complex numbers (numpy would drop the imaginary part).

    Examples
    --------
    >>> reject_complex("z", [1.0, 2.0])
    >>> reject_complex("z", [1j])
    Traceback (most recent call last):
    ...
    TypeError: z must be real, got complex values
    """
    if isinstance(value, complex):
        raise TypeError(f"{name} must be real, got complex values")
    try:
        cplx = np.iscomplexobj(value)
    except (TypeError, ValueError):  # ragged or odd: the conversion that follows names it
        return
    if cplx:
        raise TypeError(f"{name} must be real, got complex values")


def reject_non_real(name: str, value: Any) -> None:
    """Raise TypeError unless `value` holds real numbers only: no complex numbers
    (:func:`reject_complex`), booleans (:func:`reject_bool`), text (numpy would parse
    ``"0.5"`` as 0.5), dates or times (numpy would count days), or masked arrays (numpy
    would drop the mask). The one check for every number that enters a filter, a
    predictor or a reader.

    Examples
    --------
    >>> reject_non_real("phi", [0.5, 1.0])
    >>> reject_non_real("phi", [True, 1.0])
    Traceback (most recent call last):
    ...
    TypeError: phi must hold numbers, got booleans
    >>> reject_non_real("phi", ["0.5", 1.0])
    Traceback (most recent call last):
    ...
    TypeError: phi must hold numbers, got text ('0.5')
    """
    reject_complex(name, value)
    reject_bool(name, value)
    odd = _not_a_number(value)
    if odd:
        raise TypeError(f"{name} must hold numbers, got {odd}")


def _not_a_number(value: Any) -> str:
    """What in `value` is not a real number ('' if nothing): text, dates, a mask."""
    if isinstance(value, np.ma.MaskedArray):
        return "a masked array (fill or drop the masked entries first)"
    if isinstance(value, str | bytes):
        return f"text ({value!r})"
    if isinstance(value, np.datetime64 | np.timedelta64):
        return "dates or times"
    if isinstance(value, np.ndarray):
        arr = value
    elif isinstance(value, list | tuple) or hasattr(value, "__array__"):
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError):  # ragged or odd: the conversion that follows names it
            return ""
    else:
        return ""
    kind = arr.dtype.kind
    if kind in "US":
        return f"text ({str(arr.flat[0])!r})" if arr.size else "text"
    if kind in "mM":
        return "dates or times"
    if kind == "O":
        for v in arr.flat:
            if isinstance(v, np.ma.MaskedArray) or v is np.ma.masked:
                return "a masked array (fill or drop the masked entries first)"
            if isinstance(v, str | bytes):
                return f"text ({str(v)!r})"
            if isinstance(v, np.datetime64 | np.timedelta64):
                return "dates or times"
    return ""


def reject_bool(name: str, value: Any) -> None:
    """Raise TypeError if `value` is a boolean or an array of booleans (numpy would take
    True as 1.0: a flag passed where numbers are due).

    Examples
    --------
    >>> reject_bool("z", [1.0, 0.0])
    >>> reject_bool("z", [True, False])
    Traceback (most recent call last):
    ...
    TypeError: z must hold numbers, got booleans
    """
    if isinstance(value, bool | np.bool_) or _holds_bool(value):
        raise TypeError(f"{name} must hold numbers, got booleans")


def _holds_bool(value: Any) -> bool:
    """Whether a (nested) list, tuple or array holds a boolean."""
    if isinstance(value, np.ndarray):
        if value.dtype == np.bool_:
            return True
        return value.dtype == object and any(isinstance(v, bool | np.bool_) for v in value.flat)
    if isinstance(value, list | tuple):
        return any(isinstance(v, bool | np.bool_) or _holds_bool(v) for v in value)
    return False


def as_finite_array(
    name: str, value: Any, shape: tuple[int, ...], *, limit: float = MAX_MAGNITUDE
) -> FloatArray:
    """Return `value` as a new float64 array of `shape`, finite and of magnitude at most
    `limit` (default :data:`MAX_MAGNITUDE`), or raise.

    Parameters
    ----------
    name : str
        The argument's name, used in the error message.
    value : array_like
        The value to convert.
    shape : tuple of int
        The expected shape.
    limit : float, optional
        The largest magnitude allowed (an adaptation gain that may wind up takes more).

    Returns
    -------
    numpy.ndarray
        A float64 copy of `value`.

    Raises
    ------
    TypeError
        If `value` is not numeric (text, booleans, complex, dates, a masked array).
    ValueError
        If the shape differs or any entry is NaN, infinite or larger than `limit`.

    Examples
    --------
    >>> as_finite_array("z", [1, 2], (2,))
    array([1., 2.])
    >>> as_finite_array("z", [1, 2], (3,))
    Traceback (most recent call last):
    ...
    ValueError: z must have shape (3,), got shape (2,)
    """
    if value is None:
        raise TypeError(f"{name} must be an array of shape {_shape_text(shape)}, got None")
    reject_non_real(name, value)
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"{name} must be a numeric array of shape {_shape_text(shape)}, "
            f"got {type(value).__name__}"
        ) from exc
    if arr.shape != shape:
        raise ValueError(
            f"{name} must have shape {_shape_text(shape)}, got shape {_shape_text(arr.shape)}"
        )
    check_magnitude(name, arr, limit=limit)
    return arr


def check_magnitude(
    name: str, arr: Any, *, allow_nan: bool = False, limit: float = MAX_MAGNITUDE
) -> None:
    """Raise ValueError unless every entry of the float array `arr` is finite with
    magnitude at most `limit`, default :data:`MAX_MAGNITUDE` (NaN allowed if `allow_nan`:
    missing values).

    The one check of finite magnitude for every number that enters a filter, predictor,
    reader or model file.

    Examples
    --------
    >>> check_magnitude("z", np.array([1.0, -2.0]))
    >>> check_magnitude("z", np.array([1e200]))
    Traceback (most recent call last):
    ...
    ValueError: z must be finite with magnitude at most 1e+30, got 1e+200
    >>> check_magnitude("z", np.array([np.nan]))
    Traceback (most recent call last):
    ...
    ValueError: z must be finite (no NaN or inf)
    """
    a = np.abs(arr)
    if (a <= limit).all():
        return
    if allow_nan and (np.isnan(a) | (a <= limit)).all():
        return
    if (not allow_nan and np.isnan(a).any()) or np.isinf(a).any():
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    big = float(np.nanmax(a))
    raise ValueError(f"{name} must be finite with magnitude at most {limit:g}, got {big:g}")


def as_finite_vector(name: str, value: Any, n: int, *, copy: bool = True) -> FloatArray:
    """:func:`as_finite_array` for a vector of length n, fast for a float64 ndarray, and of
    finite magnitude (:func:`check_magnitude`): the per-step inputs of a filter
    (features, measurements).

    They are usually float64 arrays of the right shape already; then only the magnitude
    is tested (and a copy made if `copy`).

    Examples
    --------
    >>> as_finite_vector("phi", np.ones(2), 2)
    array([1., 1.])
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (n,):
        if not (np.abs(value) <= MAX_MAGNITUDE).all():
            check_magnitude(name, value)
        return value.copy() if copy else value
    out = as_finite_array(name, value, (n,))
    check_magnitude(name, out)
    return out


def check_choice(name: str, value: Any, allowed: tuple[Any, ...]) -> Any:
    """`value` if it is one of `allowed` (strings or None), else a ValueError naming it.

    A class lists its options' values once, in ``_choices``, and checks them when it is
    made; the model-file codec checks a loaded object's options against the same list.
    """
    if not (value is None or isinstance(value, str)) or value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def check_range(
    name: str,
    value: Any,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return `value` as a float inside the interval, or raise ValueError.

    Examples
    --------
    >>> check_range("lam1", 0.5, 0.0, 1.0, low_open=True)
    0.5
    >>> check_range("lam1", 0.0, 0.0, 1.0, low_open=True)
    Traceback (most recent call last):
    ...
    ValueError: lam1 must be in (0, 1], got 0.0
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    left = "(" if low_open else "["
    right = ")" if high_open else "]"
    text = f"{left}{low:g}, {high:g}{right}"
    too_low = v <= low if low_open else v < low
    too_high = v >= high if high_open else v > high
    if not np.isfinite(v) or too_low or too_high:
        raise ValueError(f"{name} must be in {text}, got {v!r}")

    return v


#: The most float64 numbers an object may allocate (2**28: 2 GiB).
MAX_FLOATS = 2**28


def check_memory(what: str, n_floats: int) -> None:
    """Raise ValueError before `what` allocates more than :data:`MAX_FLOATS` numbers
    (sizes that would end in a MemoryError, or swap the machine, deep inside numpy).

    Examples
    --------
    >>> check_memory("RLSPAAFilter", 10**12)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: RLSPAAFilter of these sizes would hold 1e+12 numbers (7.5e+03 GiB); ...
    """
    if n_floats > MAX_FLOATS:
        raise ValueError(
            f"{what} of these sizes would hold {n_floats:.2g} numbers ({n_floats * 8 / 2**30:.2g}"
            f" GiB); the most is {MAX_FLOATS:.2g} (2 GiB): give fewer features, outputs, "
            "filters or a shorter window"
        )


def check_int(name: str, value: Any, minimum: int = 1, maximum: int | None = None) -> int:
    """Return `value` as an int of at least `minimum` (and at most `maximum`), or raise.

    Examples
    --------
    >>> check_int("window", 3)
    3
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {int(value)}")
    if maximum is not None and int(value) > maximum:
        raise ValueError(f"{name} must be an integer <= {maximum}, got {int(value)}")
    return int(value)


#: The smallest initial gain F0 of an RLS filter (a smaller one underflows its inverse).
F0_MIN = 1e-30


def as_parameter(name: str, value: Any) -> Any:
    """A gain or noise option (F0, var_w): a float, or a read-only float array, finite
    and of magnitude at most :data:`MAX_MAGNITUDE`; a scalar F0 at least :data:`F0_MIN`,
    any other scalar at least 0. The filter checks an array's shape and definiteness.

    Examples
    --------
    >>> as_parameter("F0", 10)
    10.0
    >>> as_parameter("F0", -1.0)
    Traceback (most recent call last):
    ...
    ValueError: F0 must be in [1e-30, 1e+30], got -1.0
    """
    if isinstance(value, bool) or value is None:
        raise TypeError(f"{name} must be a number or an array of numbers, got {value!r}")
    if isinstance(value, (int, float, np.integer, np.floating)):
        return check_range(name, value, F0_MIN if name == "F0" else 0.0, MAX_MAGNITUDE)
    reject_non_real(name, value)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number or an array of numbers") from exc
    check_magnitude(name, arr)
    arr.setflags(write=False)
    return arr


def as_covariance(
    name: str, value: Any, dim: int, *, definite: bool = False, limit: float = MAX_MAGNITUDE
) -> FloatArray:
    """Return a (dim, dim) covariance from a scalar, a diagonal vector or a full matrix.

    A scalar ``v`` means ``v * I``; a vector of length `dim` means ``diag(v)``. The
    result must be symmetric and positive semi-definite (positive definite if `definite`),
    with entries of magnitude at most `limit`.

    Examples
    --------
    >>> as_covariance("var_w", 2.0, 2)
    array([[2., 0.],
           [0., 2.]])
    >>> as_covariance("var_w", [1.0, -1.0], 2)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: var_w must be positive semi-definite (variances >= 0), got a minimum ...
    """
    kind = "positive definite" if definite else "positive semi-definite"
    reject_non_real(name, value)
    try:
        arr = np.array(value, dtype=np.float64, copy=True) if value is not None else None
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"{name} must be a scalar, a ({dim},) vector or a ({dim}, {dim}) matrix of "
            f"numbers, got {type(value).__name__}"
        ) from exc
    if arr is None:
        raise TypeError(f"{name} must be a scalar, a ({dim},) vector or a ({dim}, {dim}) matrix")
    if arr.ndim == 0:
        arr = float(arr) * np.eye(dim)
    elif arr.shape == (dim,):
        arr = np.diag(arr)
    elif arr.shape != (dim, dim):
        raise ValueError(
            f"{name} must be a scalar, a ({dim},) vector or a ({dim}, {dim}) matrix, "
            f"got shape {_shape_text(arr.shape)}"
        )
    check_magnitude(name, arr, limit=limit)
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric")
    arr = 0.5 * (arr + arr.T)
    # on the scaled matrix, so that a huge (wound-up) one does not overflow the solver
    low = float(np.linalg.eigvalsh(arr / scale)[0]) * scale
    if (definite and low <= 0.0) or low < -1e-12 * scale:
        raise ValueError(
            f"{name} must be {kind} (variances {'>' if definite else '>='} 0), "
            f"got a minimum eigenvalue of {low:.3g}"
        )
    return arr


def as_positive_definite(name: str, value: Any, dim: int) -> FloatArray:
    """Like :func:`as_covariance` but strictly positive definite (an initial gain).

    Examples
    --------
    >>> as_positive_definite("F0", 1000.0, 2)
    array([[1000.,    0.],
           [   0., 1000.]])
    """
    return as_covariance(name, value, dim, definite=True)


def as_positions(name: str, value: Any) -> FloatArray:
    """A (T, 3) float64 copy of positions; NaN rows (missing frames) kept, inf rejected.

    A row with any NaN becomes a whole NaN row: a missing frame.

    Examples
    --------
    >>> as_positions("positions", [[0, 0, 0], [1, float("nan"), 1]])
    array([[ 0.,  0.,  0.],
           [nan, nan, nan]])
    """
    reject_non_real(name, value)
    try:
        P = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape (T, 3)") from exc
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"{name} must have shape (T, 3), got shape {_shape_text(P.shape)}")
    if np.isinf(P).any():
        raise ValueError(f"{name} must not be infinite (a missing frame is a NaN row)")
    check_magnitude(name, P, allow_nan=True)
    P[np.isnan(P).any(axis=1)] = np.nan
    return P
