"""Impossible frames of raw recordings: trimmed at the ends, missing inside, named."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nnrls.data import Trajectory, TrajectorySet
from nnrls.data.glitches import DataGlitchWarning, bad_frames, clean_positions, mark_glitches


def walk(T: int = 120, speed: float = 1.5, fps: float = 120.0) -> np.ndarray:
    t = np.arange(T) / fps
    return np.column_stack([speed * t + 0.3, 0.2 * np.sin(6 * t) + 1.0, 0.9 + 0 * t])


def test_leading_origin_frames_and_a_trailing_spike_are_trimmed() -> None:
    P = walk()
    P[:4] = 0.0  # an initialisation pose
    P[-2:] += 3.0  # two frames far away
    with pytest.warns(DataGlitchWarning, match=r"take-1: the first 4 frames trimmed; the last 2"):
        out, rep = clean_positions(P, 120.0, "take-1")
    assert (rep.trimmed_start, rep.trimmed_end, rep.missing) == (4, 2, ())
    np.testing.assert_array_equal(out, P[4:-2])


def test_an_interior_spike_becomes_missing_frames() -> None:
    P = walk()
    P[50:52] += np.array([0.5, 0.0, 0.0])  # a swapped marker for two frames
    with pytest.warns(DataGlitchWarning, match="frames 50, 51 marked missing"):
        out, rep = clean_positions(P, 120.0, "t")
    assert rep.missing == (50, 51) and out.shape == P.shape
    assert np.isnan(out[50:52]).all() and np.isfinite(np.delete(out, [50, 51], 0)).all()


def test_fast_real_motion_is_kept_and_nothing_is_said(recwarn: pytest.WarningsRecorder) -> None:
    P = walk(speed=15.0)  # a sprinting foot, 15 m/s, every frame
    out, rep = clean_positions(P, 120.0, "sprint")
    assert not rep.changed and not recwarn.list
    np.testing.assert_array_equal(out, P)
    # a long piece on either side of one jump is kept (a real discontinuity of the take)
    Q = walk()
    Q[60:] += 1.0
    assert not bad_frames(Q, 120.0).any()


def test_joints_and_missing_frames() -> None:
    J = np.stack([walk(), walk() + 0.5], axis=1)  # (T, 2 joints, 3)
    J[:, 1][70] += 2.0  # one joint glitches for one frame
    J[30] = np.nan  # already missing: not a glitch
    bad = bad_frames(J, 120.0)
    assert np.flatnonzero(bad).tolist() == [70]
    with pytest.warns(DataGlitchWarning, match="every frame"):
        out, rep = clean_positions(np.zeros((5, 3)), 30.0, "empty")
    assert out.shape == (0, 3) and rep.trimmed_start == 5


def test_the_cmu_set_trims_run_mat_take_9(data_dir: object) -> None:
    from nnrls.data import load_dataset
    from nnrls.data.cmu import read_run_mat

    with pytest.warns(DataGlitchWarning, match="cmu-runmat-09: the first 4 frames trimmed"):
        train, test = load_dataset("cmu")
    trials = {t.trial_id: t for t in [*train, *test]}
    raw = read_run_mat()[9]
    assert trials["cmu-runmat-09"].positions.shape[0] == raw.shape[0] - 4
    assert trials["cmu-runmat-09"].meta["glitches"]
    assert sum(bool(t.meta.get("glitches")) for t in trials.values()) == 1


def test_millimetre_positions_get_a_unit_hint() -> None:
    """A walk recorded in millimetres at 30 fps moves 'metres' a frame: the warning says
    which option reads it (it only said the frames were impossible)."""
    t = np.arange(60) / 30.0
    mm = np.column_stack([1000.0 * t, 300.0 + 0 * t, 900.0 + 50.0 * np.sin(t)])
    with pytest.warns(DataGlitchWarning, match="--unit 0.001"):
        clean_positions(mm, 30.0, "walk-mm")
    with pytest.warns(DataGlitchWarning, match="walk-mm: the positions reach .* --unit 0.001"):
        mark_glitches(TrajectorySet([Trajectory(mm, 1, "walk-mm", fps=30.0)], "mine"))
    with pytest.warns(DataGlitchWarning) as record:  # metres: no hint
        clean_positions(np.vstack([np.zeros((2, 3)), mm[2:] / 1000.0]), 30.0, "walk-m")
    assert all("--unit" not in str(w.message) for w in record)


def test_a_far_recording_warns_with_the_unit_hint_category() -> None:
    """The command line refuses data whose cleaning warned of positions beyond 50 m (a
    recording in centimetres whose far frames were trimmed left a few near ones that
    were fitted); the category, not the text, carries it."""
    from nnrls.data.glitches import UnitHintWarning

    P = np.column_stack([np.linspace(0, 80, 40), np.zeros(40), np.full(40, 1.0)])
    P[:5] = 0.0  # a joint at the origin: trimmed
    with pytest.warns(UnitHintWarning, match="--unit 0.01"):
        clean_positions(P, 30.0, "cm")
    near = P / 100
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        clean_positions(near, 30.0, "m")
    assert said and all(w.category is DataGlitchWarning for w in said)
