r"""The paper's two artificial data sets.

TV, time-varying
    :math:`x(t) = a_x (t+w)^2 + b_x (t+w)`, likewise y and z, for t in [0, 5] s every
    0.05 s (101 samples), two classes, metres. The noise w is added to the time: drawn
    uniformly and independently for every sample and axis from
    [-`time_noise`, `time_noise`]. The paper's text says [-1, 1]; the authors'
    generator used half a sample period, 0.025 s, which is our default.
TI, time-invariant
    :math:`x(t+\Delta t) = a_x x(t)^2 + b_x x(t) + w`, likewise y and z, with
    :math:`\Delta t` = 0.05 s, in decimetres (converted to metres), 100 samples, a random
    initial position drawn uniformly from [-`init_range`, `init_range`] dm per axis and
    uniform noise w from [-`noise`, `noise`] dm. The paper gives neither the range of the
    initial position nor the size of the noise; our defaults (0.5 dm and 0.01 dm) are
    choices, documented here.

Both take an explicit seed or :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validation import FloatArray, check_int
from .trajectory import Trajectory, TrajectorySet

__all__ = ["TI_CLASSES", "TV_CLASSES", "generate_ti", "generate_tv"]

#: ``[a_x, b_x, a_y, b_y, a_z, b_z]`` of the two TV classes (metres, seconds).
TV_CLASSES: tuple[tuple[float, ...], ...] = (
    (0.4, -2.0, 0.0, 0.9, 0.0, 1.05),
    (0.41, -1.9, 1.0, 0.9, 0.0, 0.95),
)
#: ``[a_x, b_x, a_y, b_y, a_z, b_z]`` of the two TI classes (decimetres).
TI_CLASSES: tuple[tuple[float, ...], ...] = (
    (0.06, 0.92, 0.0, 0.9, 0.0, 1.05),
    (0.061, 0.93, 0.0, 1.05, 0.0, 0.96),
)


def _rng(seed: int | np.random.Generator) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _coefficients(classes: Sequence[Sequence[float]]) -> list[FloatArray]:
    out = []
    for c in classes:
        arr = np.asarray(c, dtype=float)
        if arr.shape != (6,):
            raise ValueError(f"each class must be [a_x, b_x, a_y, b_y, a_z, b_z], got {arr.shape}")
        out.append(arr)
    return out


def generate_tv(
    *,
    trials_per_class: int = 50,
    classes: Sequence[Sequence[float]] = TV_CLASSES,
    duration: float = 5.0,
    dt: float = 0.05,
    time_noise: float = 0.025,
    seed: int | np.random.Generator = 0,
) -> TrajectorySet:
    """The artificial time-varying data set (TV).

    Examples
    --------
    >>> tv = generate_tv(trials_per_class=2, seed=0)
    >>> len(tv), len(tv[0]), tv.label_counts()
    (4, 101, {1: 2, 2: 2})
    """
    rng = _rng(seed)
    n = check_int("trials_per_class", trials_per_class)
    t = np.arange(round(duration / dt) + 1) * dt
    out = []
    for label, coef in enumerate(_coefficients(classes), start=1):
        a, b = coef[0::2], coef[1::2]
        for i in range(n):
            tau = t[:, None] + rng.uniform(-time_noise, time_noise, size=(t.size, 3))
            pos = a * tau**2 + b * tau
            out.append(
                Trajectory(
                    pos,
                    label,
                    f"tv-{label}-{i:03d}",
                    fps=1.0 / dt,
                    label_name=f"class {label}",
                    subject="synthetic",
                    joint="point",
                    source="generated:tv",
                )
            )
    return TrajectorySet(out, "tv")


def generate_ti(
    *,
    trials_per_class: int = 50,
    classes: Sequence[Sequence[float]] = TI_CLASSES,
    samples: int = 100,
    dt: float = 0.05,
    init_range: float = 0.5,
    noise: float = 0.01,
    seed: int | np.random.Generator = 0,
) -> TrajectorySet:
    """The artificial time-invariant data set (TI); positions returned in metres.

    Examples
    --------
    >>> ti = generate_ti(trials_per_class=1, seed=0)
    >>> len(ti[0]), ti[0].fps
    (100, 20.0)
    """
    rng = _rng(seed)
    n = check_int("trials_per_class", trials_per_class)
    T = check_int("samples", samples, 2)
    out = []
    for label, coef in enumerate(_coefficients(classes), start=1):
        a, b = coef[0::2], coef[1::2]
        for i in range(n):
            x = np.empty((T, 3))
            x[0] = rng.uniform(-init_range, init_range, size=3)
            w = rng.uniform(-noise, noise, size=(T - 1, 3))
            for k in range(T - 1):
                x[k + 1] = a * x[k] ** 2 + b * x[k] + w[k]
            out.append(
                Trajectory(
                    x / 10.0,
                    label,
                    f"ti-{label}-{i:03d}",
                    fps=1.0 / dt,
                    label_name=f"class {label}",
                    subject="synthetic",
                    joint="point",
                    source="generated:ti",
                )
            )
    return TrajectorySet(out, "ti")
