"""The data sets: rebuilt trials regenerate the authors' windows; a correct CMU wrist."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nnrls.data import (
    generate_ti,
    generate_tv,
    list_datasets,
    load_authors_windows,
    load_cmu,
    load_cmu_paper,
    load_dataset,
    load_kinect,
    make_windows,
    read_run_mat,
    smooth_positions,
)
from nnrls.data.asfamc import forward_kinematics, read_amc, read_asf
from nnrls.data.authors import CMU_UNIT
from nnrls.data.directory import find_file


def test_kinect_rebuild_regenerates_the_authors_windows(data_dir: Path) -> None:
    train, test = load_kinect()
    assert (len(train), train.n_frames, len(test), test.n_frames) == (88, 16284, 10, 791)
    assert train.label_counts() == {1: 40, 2: 48} and test.label_counts() == {1: 5, 2: 5}
    stored = load_authors_windows("kinect")
    assert stored.test_S is not None and stored.test_X is not None
    for part, S, X in (
        (train, stored.train_S, stored.train_X),
        (test, stored.test_S, stored.test_X),
    ):
        w = make_windows(part)  # "auto": already smoothed, so not smoothed again
        assert w.S.shape == S.shape and w.X.shape == X.shape
        assert np.max(np.abs(w.S - S)) == 0.0 and np.max(np.abs(w.X - X)) == 0.0
    tr = train[0]
    assert tr.timestamps is not None and tr.timestamps[0] == 0.0
    assert 25.0 < tr.fps < 35.0 if tr.fps else False
    assert np.all(np.diff(tr.timestamps) > 0)


def test_cmu_paper_rebuild_and_units(data_dir: Path) -> None:
    full = load_cmu_paper()
    assert len(full) == 67 and full.n_frames == 29934
    assert full.label_counts() == {1: 25, 2: 12, 3: 30}
    assert {tr.label_name for tr in full} == {"jump", "run", "walk"}
    stored = load_authors_windows("cmu")
    w = make_windows(full)
    np.testing.assert_allclose(w.S[:, :9] / CMU_UNIT, stored.train_S[:, :9], rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.X / CMU_UNIT, stored.train_X, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(w.S[:, 9:], stored.train_S[:, 9:])


def test_run_mat_the_authors_way_gives_the_label_2_rows(data_dir: Path) -> None:
    """Values 81..83 of each frame, smoothed, are exactly the cmu_data.mat run trials."""
    import scipy.io

    cells = scipy.io.loadmat(find_file("Human-Motion-Prediction/data2/run.mat"))["run"].ravel()
    runs = [tr for tr in load_cmu_paper() if tr.label == 2]
    assert len(runs) == 12 and len(cells) == 14
    for tr, cell in zip(runs, cells[2:], strict=True):  # the first takes were held out
        frames = np.asarray(cell, float).reshape(-1, 93)
        authors_way = smooth_positions(frames[:, 81:84])
        np.testing.assert_allclose(tr.positions / CMU_UNIT, authors_way, rtol=0, atol=1e-12)


def bone_lengths(joints: np.ndarray, parents: list[int]) -> np.ndarray:
    return np.stack(
        [np.linalg.norm(joints[:, b] - joints[:, p], axis=1) for b, p in enumerate(parents) if b]
    )


def test_run_mat_read_coordinate_major_is_a_rigid_skeleton(data_dir: Path) -> None:
    sk = read_asf(find_file("cmu-asf-amc/subject02/02.asf"))  # same 31-joint topology
    parents = [0] + [sk.joint_index(sk.bones[b].parent or "root") for b in sk.order[1:]]
    for right, wrong in zip(read_run_mat(True), read_run_mat(False), strict=True):
        good = bone_lengths(right, parents)
        assert np.max(np.std(good, axis=1)) < 1e-9  # constant over frames
        bad = bone_lengths(wrong, parents)
        assert np.max(np.std(bad, axis=1)) > 0.1  # the frame-major reading is no skeleton
        elbow = np.linalg.norm(right[:, 27] - right[:, sk.joint_index("rhumerus")], axis=1)
        assert np.std(elbow) < 1e-9 and np.mean(elbow) > 1.0  # wrist-elbow distance fixed


def test_asf_amc_forward_kinematics_is_rigid_and_plausible(data_dir: Path) -> None:
    sk = read_asf(find_file("cmu-asf-amc/subject02/02.asf"))
    assert len(sk.joint_names) == 31 and sk.joint_index("rwrist") == 27
    parents = [0] + [sk.joint_index(sk.bones[b].parent or "root") for b in sk.order[1:]]
    expected = sk.length_unit * np.array(
        [sk.bones[b].length * np.linalg.norm(sk.bones[b].direction) for b in sk.order[1:]]
    )
    for take in ("02_01", "02_03", "02_04"):
        J = forward_kinematics(sk, read_amc(find_file(f"cmu-asf-amc/subject02/{take}.amc")))
        lengths = bone_lengths(J, parents)
        np.testing.assert_allclose(lengths, np.repeat(expected[:, None], J.shape[0], 1), atol=1e-9)
        toes = J[:, [sk.joint_index("ltoes"), sk.joint_index("rtoes")], 1]
        assert -0.05 < toes.min() < 0.05  # a foot touches the floor (y up, metres)
        assert 1.4 < J[:, sk.joint_index("head"), 1].mean() < 1.8


def test_corrected_cmu_data_set(data_dir: Path) -> None:
    full = load_cmu()
    assert full.label_counts() == {1: 3, 2: 15, 3: 2}
    assert all(tr.joint == "rwrist" and tr.meta["smooth"] for tr in full)
    walk = [tr for tr in full if tr.label_name == "walk"]
    # walking: the wrist moves forward about 1.4 m per 1.4 s segment at hip height
    assert all(0.6 < tr.positions[:, 1].mean() < 1.2 for tr in walk)
    train, test = load_dataset("cmu", seed=0)
    assert set(test.label_counts()) == {1, 2, 3}
    assert not {t.trial_id for t in train} & {t.trial_id for t in test}
    whole = load_cmu(segment_seconds=None)
    assert whole.label_counts() == {1: 1, 2: 15, 3: 1}


def test_generators_follow_their_formulas() -> None:
    tv = generate_tv(trials_per_class=2, time_noise=0.0, seed=0)
    t = np.arange(101) * 0.05
    np.testing.assert_allclose(tv[0].positions[:, 0], 0.4 * t**2 - 2 * t, atol=1e-12)
    np.testing.assert_allclose(tv[3].positions[:, 1], 1.0 * t**2 + 0.9 * t, atol=1e-12)
    ti = generate_ti(trials_per_class=1, noise=0.0, seed=0)
    x = ti[1].positions * 10.0  # decimetres
    np.testing.assert_allclose(x[1:, 1], 1.05 * x[:-1, 1], rtol=1e-12)
    np.testing.assert_allclose(x[1:, 0], 0.061 * x[:-1, 0] ** 2 + 0.93 * x[:-1, 0], rtol=1e-12)
    a, b = generate_tv(seed=5), generate_tv(seed=5)
    assert len(a) == 100 and all(
        np.array_equal(p.positions, q.positions) for p, q in zip(a, b, strict=True)
    )
    noisy = generate_tv(trials_per_class=1, seed=1)
    assert 0 < np.max(np.abs(noisy[0].positions[:, 0] - (0.4 * t**2 - 2 * t))) < 0.025 * 2.1


def test_load_dataset_entry_point() -> None:
    assert list_datasets() == ["tv", "ti", "kinect", "cmu-paper", "cmu", "bandai"]
    train, test = load_dataset("ti", seed=3)
    assert len(train) == 80 and len(test) == 20
    assert train.label_counts() == {1: 40, 2: 40}
    with pytest.raises(ValueError, match="unknown data set 'mocap'"):
        load_dataset("mocap")


@pytest.mark.parametrize(
    ("name", "n_train", "n_test"),
    [("kinect", 88, 10), ("cmu", 15, 5), ("cmu-paper", 54, 13), ("tv", 80, 20)],
)
def test_the_built_in_splits_stay_as_they_were(
    data_dir: Path, name: str, n_train: int, n_test: int
) -> None:
    """The built-in sets' own splits (seed 0) do not move when the user-data split does
    (a user's trials are split by group; the built-in sets by their protocols)."""
    train, test = load_dataset(name, seed=0)
    assert (len(train), len(test)) == (n_train, n_test)
