r"""The options of RLS-PAA, written once: :class:`RLSPAAConfig`.

Every RLS-PAA filter (:class:`~nnrls.filters.RLSPAAFilter`,
:class:`~nnrls.filters.LinearRLSPAAFilter`) and every predictor built on one takes the
same options. They are the fields of one frozen dataclass; a filter accepts either a
``config=`` or the fields as keyword arguments (``RLSPAAFilter(41, 9, lam1=0.99)``), and
``config.replace(lam1=0.99)`` gives a modified copy.

The defaults are safe: stabilised forgetting (``anti_windup="regularized"``) keeps the
gain bounded by F0 whatever the data, and a failed health check raises
:class:`~nnrls.filters.FilterDivergenceError` rather than returning NaN. The paper's
exact algorithm is the explicit preset :meth:`RLSPAAConfig.paper` (plain forgetting),
and the authors' stored runs use :meth:`RLSPAAConfig.authors`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np

from .._validation import as_parameter, check_int, check_range

__all__ = ["ANTI_WINDUP", "MSEE_MODES", "ON_DIVERGENCE", "AntiWindup", "MseeMode",
    "OnDivergence", "RLSPAAConfig"]  # fmt: skip

MseeMode = Literal["structured", "dense", "off"]
AntiWindup = Literal["regularized"]
OnDivergence = Literal["raise", "reset"]
Backend = Literal["numpy", "compiled"]

MSEE_MODES: tuple[MseeMode, ...] = ("structured", "dense", "off")
ANTI_WINDUP: tuple[AntiWindup | None, ...] = ("regularized", None)
ON_DIVERGENCE: tuple[OnDivergence, ...] = ("raise", "reset")
BACKENDS: tuple[Backend, ...] = ("numpy", "compiled")


@dataclass(frozen=True, eq=False)
class RLSPAAConfig:
    r"""The options of an RLS-PAA filter (the paper's, with stabilised forgetting).

    Parameters
    ----------
    lam1 : float, default 0.998
        Forgetting factor :math:`\lambda_1 \in (0, 1]`.
    lam2 : float, default 1.0
        Gain weight :math:`\lambda_2 \in [0, 2]`.
    F0 : float or array_like, default 1000
        Initial gain; a scalar means ``F0 * I``, a vector its diagonal.
    var_w : float or array_like, default 1e-4
        Measurement noise :math:`W = \mathrm{Var}(w_k)`: a scalar (``var_w * I``), the
        diagonal, or the full (n_outputs, n_outputs) matrix.
    window : int, default 10
        :math:`n_w`, the number of recent parameter changes averaged into
        :math:`d\theta_k`.
    msee : {"structured", "dense", "off"}, default "structured"
        How the MSEE is propagated: the structured update (RLSPAAFilter: the factor N of
        :math:`P = W \otimes N`; LinearRLSPAAFilter: a dense central P), the paper's
        literal formula (LinearRLSPAAFilter only, the tests' reference, O(p^3) a step),
        or not at all (theta and F only).
    drift : bool, default True
        Include the drift terms :math:`d\theta_k`; False propagates the MSEE of a
        time-invariant parameter.
    anti_windup : {"regularized", None}, default "regularized"
        ``"regularized"``: stabilised forgetting (Kulhavý and Zarrop),
        :math:`F^{-1} \leftarrow \lambda_1 F^{-1} + (1-\lambda_1) F_0^{-1}` in ``predict``,
        carried in information form (:math:`R = F^{-1}`), which keeps
        :math:`F \le F_0` in every direction, excited or not. ``None``: the paper's plain
        forgetting :math:`F \leftarrow F/\lambda_1`, under which the gain grows like
        :math:`\lambda_1^{-k}` in directions the data never excite (dead ReLU units, a
        person standing still) until it overflows; use it to reproduce the paper.
    on_divergence : {"raise", "reset"}, default "raise"
        What a failed health check (a non-finite parameter, innovation or forecast, or a
        non-positive RLS denominator) does: raise
        :class:`~nnrls.filters.FilterDivergenceError` leaving the filter at its last good
        step, or reset the failed filters to their initial state and warn.
    backend : {"numpy", "compiled"}, default "numpy"
        ``"compiled"`` runs :class:`~nnrls.filters.RLSPAAFilter`'s step as one numba
        kernel (the ``fast`` extra, ``pip install 'nnrls[fast]'``) on the same arrays
        as the numpy step (:mod:`nnrls.filters.rls_paa_kernel`).

    Examples
    --------
    >>> cfg = RLSPAAConfig(lam1=0.99)
    >>> cfg.replace(F0=10.0).F0, cfg.lam1
    (10.0, 0.99)
    """

    lam1: float = 0.998
    lam2: float = 1.0
    F0: Any = 1000.0
    var_w: Any = 1e-4
    window: int = 10
    msee: MseeMode = "structured"
    drift: bool = True
    anti_windup: AntiWindup | None = "regularized"
    on_divergence: OnDivergence = "raise"
    backend: Backend = "numpy"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "lam1", check_range("lam1", self.lam1, 0.0, 1.0, low_open=True))
        set_(self, "lam2", check_range("lam2", self.lam2, 0.0, 2.0))
        set_(self, "window", check_int("window", self.window, maximum=10**6))
        if self.msee not in MSEE_MODES:
            raise ValueError(f"msee must be one of {MSEE_MODES}, got {self.msee!r}")
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(
                f"anti_windup must be one of {ANTI_WINDUP}, got {self.anti_windup!r}"
                + (
                    " (the bounded-trace option was removed: see the docs)"
                    if str(self.anti_windup) == "trace"
                    else ""
                )
            )
        if not isinstance(self.drift, (bool, np.bool_)):
            raise TypeError(f"drift must be True or False, got {self.drift!r}")
        set_(self, "drift", bool(self.drift))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.on_divergence not in ON_DIVERGENCE:
            raise ValueError(
                f"on_divergence must be one of {ON_DIVERGENCE}, got {self.on_divergence!r}"
            )
        set_(self, "F0", as_parameter("F0", self.F0))
        set_(self, "var_w", as_parameter("var_w", self.var_w))

    @classmethod
    def paper(cls, **options: Any) -> RLSPAAConfig:
        """The paper's exact algorithm: plain forgetting, no anti-windup (F0 1000, lam1 0.998).

        Examples
        --------
        >>> RLSPAAConfig.paper().anti_windup is None
        True
        """
        return cls(anti_windup=None).replace(**options)

    @classmethod
    def authors(cls, **options: Any) -> RLSPAAConfig:
        """The settings of the authors' stored runs: F0 1e4, W = 0.02^2, plain forgetting.

        (Their theta0 = 0 is the filter's default initial theta.)
        """
        return cls(F0=1e4, var_w=0.02**2, anti_windup=None).replace(**options)

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        """The names of the options (the dataclass fields)."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def build(cls, config: RLSPAAConfig | None = None, **options: Any) -> RLSPAAConfig:
        """`config` (default: the defaults) with `options` replaced; unknown names raise."""
        unknown = set(options) - set(cls.option_names())
        if unknown:
            raise TypeError(
                f"unknown RLS-PAA options {sorted(unknown)}; the options are "
                f"{list(cls.option_names())}"
            )
        if config is not None and not isinstance(config, RLSPAAConfig):
            raise TypeError(f"config must be an RLSPAAConfig, got {type(config).__name__}")
        base = config if config is not None else cls()
        return base.replace(**options) if options else base

    def replace(self, **changes: Any) -> RLSPAAConfig:
        """A copy with some options changed (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The options as plain Python values (arrays as nested lists)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items())
        return f"RLSPAAConfig({body})"
