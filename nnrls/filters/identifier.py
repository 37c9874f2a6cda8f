r"""The identifier-based algorithm (Ravichandar and Dani) as a filter object.

A neural identifier of the window dynamics whose weights are all adapted online, as the
paper's authors ran it (``class_path/id.m`` and ``id_demo.m`` of their code). With
:math:`\hat x` the estimate of the current window (3N values),
:math:`\hat s = [\hat x, a, 1]`, hidden pre-activation :math:`l = \hat s U`, sigmoid
:math:`\sigma`, :math:`\hat f = \sigma(l) W`, observed window x and error
:math:`\tilde x = x - \hat x` (row vectors, as in the authors' code):

.. math::

    \mu &= k\tilde x - k\tilde x_0 + v, \qquad
    \dot{\hat x} = \hat f + \mu, \qquad
    \dot v = (k\alpha + \gamma)\tilde x + \beta_1 \operatorname{sgn}(\tilde x), \\
    \dot W &= \Gamma_W\, \Sigma' U_x^T \dot{\hat x}^T \tilde x, \quad
    \dot U_x = \Gamma_{U_x}\, \dot{\hat x}^T \tilde x W^T \Sigma', \quad
    \dot U_a = \Gamma_{U_a}\, \dot a\, \tilde x W^T \Sigma',

with :math:`\Sigma'` the diagonal of sigmoid derivatives at l (the authors' central
difference of step 0.1, or the exact derivative), :math:`U_x` the rows of U for the
window, :math:`U_a` the label's row, and :math:`\dot a = \tilde a / \Delta`, the change
of the label over one step of the pass. One Euler step of size :math:`\Delta` per
observed window: :math:`\hat x` always moves; the weights and v move only while every
:math:`|\tilde x_i|` is at most the threshold. The bias row of U never moves.

The authors' network for it is the RLS network's: ``U = W1 W2`` (the first two weight
matrices multiplied, biases dropped) and ``W = W3`` (:meth:`IdentifierFilter.from_network`).
The authors' MATLAB ran in single precision (their weights are float32):
``dtype="float32"`` follows it, float64 is the default.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, NamedTuple

import numpy as np

from .._validation import MAX_MAGNITUDE, FloatArray, as_finite_array, check_int, check_range
from ._filterpy import filter_repr, read_only
from .errors import FilterDivergenceError

__all__ = [
    "IdentifierFilter",
    "IdentifierSettings",
    "IdentifierState",
    "identifier_step",
]


@dataclass(frozen=True)
class IdentifierSettings:
    """The gains of the identifier; the defaults are the authors' (``id_demo.m``).

    Attributes
    ----------
    k, alpha, gamma, beta1 : float
        Feedback and RISE gains (60, 15, 150, 3.75).
    delta : float
        Euler step :math:`\\Delta` (0.03).
    gamma_w, gamma_ux, gamma_ua : float
        Learning rates :math:`\\Gamma_W = 0.1 I`, :math:`\\Gamma_{U_x} = 0.2 I`,
        :math:`\\Gamma_{U_a} = 0.2` (``Gamma_Ug`` in the authors' code).
    threshold : float
        The weights and v freeze while any :math:`|\\tilde x_i|` exceeds it. The
        authors' code says 0.2, but their stored runs are reproduced only with about 3
        (any value from 2.6 to 3.1): 3 is the default, in the data's units.
    derivative : {"central", "exact"}
        The sigmoid's derivative: the authors' central difference of step 0.1, or
        :math:`\\sigma(1-\\sigma)` (they agree to about 1e-8 on the sigmoid's scale).
    """

    k: float = 60.0
    alpha: float = 15.0
    gamma: float = 150.0
    beta1: float = 3.75
    delta: float = 0.03
    gamma_w: float = 0.1
    gamma_ux: float = 0.2
    gamma_ua: float = 0.2
    threshold: float = 3.0
    derivative: Literal["central", "exact"] = "central"

    def __post_init__(self) -> None:
        for name in ("k", "alpha", "gamma", "beta1", "gamma_w", "gamma_ux", "gamma_ua"):
            check_range(name, getattr(self, name), 0.0, MAX_MAGNITUDE)
        check_range("delta", self.delta, 0.0, MAX_MAGNITUDE, low_open=True)
        check_range("threshold", self.threshold, 0.0, np.inf, low_open=True)
        if self.derivative not in ("central", "exact"):
            raise ValueError(f"derivative must be 'central' or 'exact', got {self.derivative!r}")

    def replace(self, **changes: Any) -> IdentifierSettings:
        """A copy with some settings changed (validated)."""
        return replace(self, **changes)


class IdentifierState(NamedTuple):
    """The identifier's state (arrays are never changed in place)."""

    U: FloatArray  #: (3N + 2, h) first layer: window rows, label row, bias row
    W: FloatArray  #: (h, 3N) second layer
    v: FloatArray  #: (3N,) the RISE integral term
    x_hat: FloatArray  #: (3N,) estimate of the current window
    x0_tilde: FloatArray  #: (3N,) the initial error of the feedback term

    def __deepcopy__(self, memo: dict[int, Any]) -> IdentifierState:
        return self  # immutable by construction


def _sigmoid(x: FloatArray) -> FloatArray:
    one = x.dtype.type(1.0)
    with np.errstate(over="ignore"):  # exp(-x) = inf gives the right limit, 0
        out: FloatArray = one / (one + np.exp(-x))
    return out


def _sigmoid_slope(layer1: FloatArray, settings: IdentifierSettings) -> FloatArray:
    if settings.derivative == "central":
        return (_sigmoid(layer1 + 0.05) - _sigmoid(layer1 - 0.05)) / 0.1
    sig = _sigmoid(layer1)
    out: FloatArray = sig * (1.0 - sig)
    return out


def identifier_step(
    state: IdentifierState,
    z: FloatArray,
    label: float,
    label_change: float,
    settings: IdentifierSettings,
    learn: bool = True,
) -> tuple[IdentifierState, FloatArray, bool]:
    """One Euler step with the observed window z; returns the new state, the error
    :math:`\tilde x = z - \\hat x` before the step, and whether the weights moved.

    Pure. A float64 state is stepped in double precision; a float32 state (the weights
    are float32) in MATLAB's single precision, operation by operation
    (:func:`_step_single`).
    """
    if state.U.dtype == np.float32:
        return _step_single(state, z, label, label_change, settings, learn)
    U, W, v, x_hat, x0t = state
    st = settings
    n = x_hat.shape[0]
    s_hat = np.concatenate([x_hat, [label, 1.0]])
    layer1 = s_hat @ U
    f_hat = _sigmoid(layer1) @ W
    x_tilde = z - x_hat
    x_dot = f_hat + (st.k * x_tilde - st.k * x0t + v)  # f_hat + mu
    moved = learn and not bool(np.any(np.abs(x_tilde) > st.threshold))
    if moved:
        v_dot = (st.k * st.alpha + st.gamma) * x_tilde + st.beta1 * np.sign(x_tilde)
        sd = _sigmoid_slope(layer1, st)
        Ux = U[:n]
        W_dot = (((st.gamma_w * sd)[:, None] * Ux.T) @ x_dot)[:, None] * x_tilde[None, :]
        Ux_dot = ((st.gamma_ux * x_dot)[:, None] * x_tilde[None, :]) @ W.T * sd[None, :]
        Ua_dot = ((st.gamma_ua * label_change / st.delta) * (x_tilde @ W.T)) * sd
        U = U.copy()
        U[:n] = Ux + Ux_dot * st.delta
        U[n] = U[n] + Ua_dot * st.delta
        W, v = W + W_dot * st.delta, v + st.delta * v_dot
    x_hat = x_hat + st.delta * x_dot
    return IdentifierState(U, W, v, x_hat, x0t), x_tilde, moved


def _step_single(
    state: IdentifierState,
    z: FloatArray,
    label: float,
    label_change: float,
    st: IdentifierSettings,
    learn: bool,
) -> tuple[IdentifierState, FloatArray, bool]:
    """The step in MATLAB's single precision, as the authors' run computed it.

    Their weights are float32, so every value computed from them is single; the data,
    the gains and a pass's starting window are double. MATLAB computes an operation that
    mixes the two in double and rounds the result to single (``r`` below), and one
    between singles in single (float32 arithmetic and products here). With this, the
    stored Kinect run is matched to 1.2e-7 and the CMU run to 7.3e-5 (tests).
    """
    f4, f8 = np.float32, np.float64

    def r(x: Any) -> FloatArray:
        out: FloatArray = np.asarray(x, dtype=f8).astype(f4)
        return out

    def single(x: FloatArray) -> bool:
        return bool(x.dtype == f4)

    U, W, v, x_hat, x0t = state  # U, W single; v and x_hat double until they meet a single
    n = x_hat.shape[0]
    s_hat = np.concatenate([np.asarray(x_hat, dtype=f8), [label, 1.0]])
    layer1 = r(s_hat) @ U if not single(x_hat) else np.concatenate([x_hat, r([label, 1.0])]) @ U
    f_hat = _sigmoid(layer1) @ W
    # obs (double) - x_hat: double while x_hat is double (a pass's start), else mixed
    x_tilde = z - x_hat if not single(x_hat) else r(z - x_hat.astype(f8))
    mu = st.k * x_tilde if not single(x_tilde) else r(st.k * x_tilde.astype(f8))
    mu = mu - st.k * x0t if not single(mu) else r(mu.astype(f8) - st.k * x0t)
    mu = mu + v if single(mu) == single(v) else r(mu.astype(f8) + v.astype(f8))
    x_dot = r(f_hat.astype(f8) + mu) if not single(mu) else f_hat + mu
    moved = learn and not bool(np.any(np.abs(x_tilde) > st.threshold))
    if moved:
        gain = st.k * st.alpha + st.gamma
        if single(x_tilde):
            v_dot = r(gain * x_tilde.astype(f8)) + r(st.beta1 * np.sign(x_tilde).astype(f8))
        else:
            v_dot = gain * x_tilde + st.beta1 * np.sign(x_tilde)
        lo, hi = r(layer1.astype(f8) - 0.05), r(layer1.astype(f8) + 0.05)
        if st.derivative == "central":
            sd = r((_sigmoid(hi) - _sigmoid(lo)).astype(f8) / 0.1)
        else:
            sig = _sigmoid(layer1)
            sd = sig * (f4(1.0) - sig)
        xt4 = x_tilde.astype(f4)
        Ux = U[:n]
        W_dot = ((r(st.gamma_w * sd.astype(f8))[:, None] * Ux.T) @ x_dot)[:, None] * xt4[None, :]
        Ux_dot = ((r(st.gamma_ux * x_dot.astype(f8))[:, None] * xt4[None, :]) @ W.T) * sd
        Ua_dot = (r(st.gamma_ua * (label_change / st.delta) * xt4.astype(f8)) @ W.T) * sd
        U = U.copy()
        U[:n] = Ux + r(Ux_dot.astype(f8) * st.delta)
        U[n] = U[n] + r(Ua_dot.astype(f8) * st.delta)
        W = W + r(W_dot.astype(f8) * st.delta)
        step = st.delta * v_dot if not single(v_dot) else r(st.delta * v_dot.astype(f8))
        v = v + step if single(v) == single(step) else r(v.astype(f8) + step.astype(f8))
    step = r(st.delta * x_dot.astype(f8))
    x_hat = r(x_hat + step.astype(f8)) if not single(x_hat) else x_hat + step
    return IdentifierState(U, W, v, x_hat, x0t), x_tilde, moved


class IdentifierFilter:
    r"""The identifier as a filter object: ``update(z)`` steps it with an observed window.

    The authors step a trial's windows in N passes, one after the other, that share the
    weights W and U and carry v over, each pass with its own estimate :math:`\hat x`:
    `passes` estimates are kept, and :meth:`restart` and :meth:`update` take the pass they
    act on. v, the integral of the RISE feedback, is one for all passes
    (``shared_v=True``, as the authors' sequential passes carry it over) or one per pass
    (the default: each estimate integrates its own error). When the passes are stepped
    interleaved in time order (causally), a shared v mixes the three estimates' errors and
    the identifier becomes unstable (RMS error 1.3 m on the Kinect test trials against
    3 cm with one v per pass).

    Parameters
    ----------
    U : array_like, shape (3N + 2, h)
        First-layer weights (rows: the window's values, the label, the bias).
    W : array_like, shape (h, 3N)
        Second-layer weights.
    settings : IdentifierSettings, optional
        The gains (the authors' by default).
    passes : int, default 1
        Number of interleaved estimates.
    shared_v : bool, default False
        One RISE integral v for all passes (the authors' sequential passes), or one each.
    dtype : {"float64", "float32"}
        Arithmetic: "float32" follows the authors' single-precision MATLAB run, operation
        by operation (their weights are float32).

    Attributes
    ----------
    x : numpy.ndarray, shape (passes, 3N)
        The estimates :math:`\hat x`; after :meth:`update`, a pass's estimate is its
        forecast of its next window.
    U, W, v : numpy.ndarray
        The adapted weights and the RISE integral term (read-only views).
    y : numpy.ndarray or None
        The last error :math:`\tilde x = z - \hat x` (before the step).
    frozen : bool
        Whether the last step left the weights alone (the threshold, or ``learn=False``).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> f = IdentifierFilter(rng.normal(size=(11, 4)) * 0.1, rng.normal(size=(4, 9)) * 0.1)
    >>> f.restart(np.zeros(9))
    >>> f.update(np.full(9, 0.01), label=1.0)
    >>> f.x.shape, bool(np.all(np.isfinite(f.y)))
    ((1, 9), True)
    """

    def __setattr__(self, name: str, value: Any) -> None:
        """The filter's counters and settings keep their kinds (``f.k = "x"`` is refused)."""
        least = {"k": 0, "n": 1, "passes": 1}
        if name in least and (type(value) is not int or not least[name] <= value <= 10**6):
            raise ValueError(f"{name} must be an integer in [{least[name]}, 1e6], got {value!r}")
        if name == "settings" and not isinstance(value, IdentifierSettings):
            raise TypeError(f"settings must be IdentifierSettings, got {value!r}")
        if name == "shared_v" and type(value) is not bool:
            raise TypeError(f"shared_v must be True or False, got {value!r}")
        object.__setattr__(self, name, value)

    def __init__(
        self,
        U: Any,
        W: Any,
        settings: IdentifierSettings | None = None,
        *,
        passes: int = 1,
        shared_v: bool = False,
        dtype: Literal["float64", "float32"] = "float64",
    ) -> None:
        if dtype not in ("float64", "float32"):
            raise ValueError(f"dtype must be 'float64' or 'float32', got {dtype!r}")
        Ua = np.asarray(U)
        if Ua.ndim != 2 or Ua.shape[0] < 3:
            raise ValueError(f"U must have shape (3N + 2, h), got {Ua.shape}")
        n, h = Ua.shape[0] - 2, Ua.shape[1]
        self.dtype = np.dtype(dtype)
        self.settings = settings or IdentifierSettings()
        if not isinstance(self.settings, IdentifierSettings):
            raise TypeError("settings must be an IdentifierSettings")
        self.n = n
        self.passes = check_int("passes", passes)
        if not isinstance(shared_v, (bool, np.bool_)):
            raise TypeError(f"shared_v must be True or False, got {shared_v!r}")
        self.shared_v = bool(shared_v)
        self._U0 = as_finite_array("U", Ua, (n + 2, h)).astype(self.dtype)
        self._W0 = as_finite_array("W", W, (h, n)).astype(self.dtype)
        self.y: FloatArray | None = None
        self.frozen = True
        self.k = 0
        self.reset()

    @classmethod
    def from_network(
        cls, hidden: Any, last: Any, settings: IdentifierSettings | None = None, **kw: Any
    ) -> IdentifierFilter:
        """The authors' construction from a two-hidden-layer network's weights.

        ``U = W1 @ W2`` (biases dropped) and ``W = W3`` (the last layer's weights).
        In float32 the product is taken in single precision, as in the authors' MATLAB.
        """
        (W1, _), (W2, _) = hidden
        dtype = np.dtype(kw.get("dtype", "float64"))
        U = np.asarray(W1).astype(dtype) @ np.asarray(W2).astype(dtype)
        return cls(U, np.asarray(last[0]).astype(dtype), settings, **kw)

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> Any:
        r"""The estimates :math:`\hat x`, (passes, 3N) (a copy)."""
        return np.array([np.asarray(x, dtype=float) for x in self._x_hat])

    @property
    def U(self) -> Any:
        """First-layer weights (read-only view)."""
        return read_only(self._U, "U")

    @property
    def W(self) -> Any:
        """Second-layer weights (read-only view)."""
        return read_only(self._W, "W")

    @property
    def v(self) -> Any:
        """The RISE integral terms, (1 or passes, 3N) (a copy)."""
        return np.array([np.asarray(v, dtype=float) for v in self._v])

    def _pass(self, pass_: int) -> int:
        p = check_int("pass_", pass_, 0)
        if p >= self.passes:
            raise ValueError(f"pass_ must be in 0..{self.passes - 1}, got {p}")
        return p

    def restart(self, x0: Any, pass_: int = 0) -> None:
        r"""Set a pass's :math:`\hat x` to a window; the weights and v carry over."""
        p = self._pass(pass_)
        self._x_hat[p] = as_finite_array("x0", x0, (self.n,))
        self._x0t[p] = np.zeros(self.n)

    def reset(self) -> None:
        """Back to the offline weights, v = 0 and zero estimates (a new trial)."""
        self._U, self._W = self._U0.copy(), self._W0.copy()
        self._v: list[FloatArray] = [
            np.zeros(self.n) for _ in range(1 if self.shared_v else self.passes)
        ]
        self._x_hat: list[FloatArray] = [np.zeros(self.n) for _ in range(self.passes)]
        self._x0t: list[FloatArray] = [np.zeros(self.n) for _ in range(self.passes)]

    def update(
        self,
        z: Any,
        label: float,
        label_change: float = 0.0,
        *,
        pass_: int = 0,
        learn: bool = True,
    ) -> None:
        r"""One Euler step of pass `pass_` with the observed window z (3N,).

        ``z=None`` is a missing window: the estimate moves on its own dynamics (zero error)
        and nothing is adapted. `label_change` is the label's change since the pass's
        previous window (:math:`\dot a \Delta`).
        """
        p = self._pass(pass_)
        if not isinstance(learn, bool | np.bool_):
            raise TypeError(f"learn must be True or False, got {learn!r}")
        if z is None:
            zz = np.asarray(self._x_hat[p], dtype=float)
            learn = False
        else:
            zz = as_finite_array("z", z, (self.n,))
        a = check_range("label", label, -MAX_MAGNITUDE, MAX_MAGNITUDE)
        da = check_range("label_change", label_change, -MAX_MAGNITUDE, MAX_MAGNITUDE)
        iv = 0 if self.shared_v else p
        state = IdentifierState(self._U, self._W, self._v[iv], self._x_hat[p], self._x0t[p])
        st, err, moved = identifier_step(state, zz, a, da, self.settings, learn)
        if not (np.isfinite(st.x_hat).all() and np.isfinite(st.W).all()):
            raise FilterDivergenceError(
                f"identifier step refused after {self.k} steps: the state is not finite"
            )
        self._U, self._W, self._v[iv], self._x_hat[p] = st.U, st.W, st.v, st.x_hat
        self.y = np.asarray(err, dtype=float) if z is not None else None
        self.frozen = not moved
        self.k += 1

    def __repr__(self) -> str:
        return filter_repr(
            self,
            {"n": self.n, "passes": self.passes, "dtype": str(self.dtype), "k": self.k},
            {"x": self.x, "v": self.v, "y": self.y},
        )
