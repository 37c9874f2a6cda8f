"""The Bandai-Namco corpus: 250 takes, 22 joints, split by style, folds by style."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nnrls.data import load_bandai, load_bandai_body, load_dataset, trial_group
from nnrls.data.bandai import BANDAI_GROUPS, split_by_style, split_styles
from nnrls.evaluation.selection import fold_indices


def test_bandai_reads_every_take_with_22_joints(data_dir: Path) -> None:
    body = load_bandai_body()
    assert len(body) == 250 and body.n_frames == 37026
    assert len(body.joints) == 22 and "Hand_R" in body.joints
    assert sorted(j for g in BANDAI_GROUPS.values() for j in g) == sorted(body.joints)
    t = body[0]
    assert t.fps == 30.0 and t.meta["group"] in {"active", "feminine", "masculine",
                                                  "normal", "youthful"}  # fmt: skip
    # bone lengths are constant over frames (forward kinematics of rigid bones, metres)
    i, j = body.joints.index("LowerArm_R"), body.joints.index("Hand_R")
    bone = np.linalg.norm(t.positions[:, i] - t.positions[:, j], axis=1)
    assert bone.std() < 1e-9 and 0.1 < bone.mean() < 0.5


def test_bandai_is_split_by_style(data_dir: Path) -> None:
    train, test = load_dataset("bandai", seed=0)
    styles_train = {tr.meta["group"] for tr in train}
    styles_test = {tr.meta["group"] for tr in test}
    assert styles_test == {"active"} and "active" not in styles_train
    assert len(test) == 50 and len(train) == 200
    assert {tr.label for tr in test} == set(range(1, 11))
    # another seed holds out another style
    _, test1 = load_dataset("bandai", seed=1)
    assert {tr.meta["group"] for tr in test1} == {"feminine"}
    # selection folds hold whole styles
    for fit, held in fold_indices(train, 3):
        assert not {trial_group(train[i]) for i in fit} & {trial_group(train[i]) for i in held}


def test_wrist_set_is_the_right_hand(data_dir: Path) -> None:
    ts = load_bandai()
    assert ts.name == "bandai" and ts[0].joint == "Hand_R" and len(ts) == 250
    with pytest.raises(ValueError, match="joint must be one of"):
        load_bandai("Tail")


def test_split_helpers_refuse_what_cannot_split() -> None:
    with pytest.raises(ValueError, match="at least 2 styles"):
        split_styles(["normal"])
    assert split_styles(["b", "a"], seed=3) == ("b", ("a",))


def test_cmu_folds_keep_the_segments_of_a_take_together(data_dir: Path) -> None:
    train, _ = load_dataset("cmu", seed=0)
    for fit, held in fold_indices(train, 3):
        assert not {trial_group(train[i]) for i in fit} & {trial_group(train[i]) for i in held}


def test_split_by_style_names_a_missing_style(data_dir: Path) -> None:
    with pytest.raises(ValueError, match="test_style must be one of"):
        split_by_style(load_bandai(), test_style="elderly")


def test_a_group_column_makes_folds_of_whole_groups() -> None:
    import pandas as pd

    from nnrls.data import from_pandas

    rows = []
    for t in range(8):
        for k in range(12):
            rows.append({"trial": f"t{t}", "frame": k, "x": 0.01 * k, "y": 0.0, "z": 0.0,
                         "label": 1, "group": f"person{t % 4}"})  # fmt: skip
    ts = from_pandas(pd.DataFrame(rows), fps=30.0)
    assert trial_group(ts[5]) == "person1"
    for fit, held in fold_indices(ts, 2):
        assert not {trial_group(ts[i]) for i in fit} & {trial_group(ts[i]) for i in held}
        assert len(held) == 4


def test_parsed_takes_are_saved_and_equal_a_fresh_parse(
    data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from nnrls.data import bandai
    from nnrls.data.readers import read_bvh_joints

    monkeypatch.setenv("NNRLS_CACHE", str(tmp_path))
    path = bandai.bandai_files()[3][0]
    P_raw, names_raw, _ = read_bvh_joints(path, unit=0.01)
    keep = [i for i, n in enumerate(names_raw) if not n.endswith("_end")]
    bandai._read_once.cache_clear()
    P, names = bandai._read(path)  # parsed, then saved
    saved = list((tmp_path / "takes").glob("*.npz"))
    assert len(saved) == 1
    np.testing.assert_array_equal(P, P_raw[:, keep])
    assert names == [names_raw[i] for i in keep]
    P[:] = 0.0  # a caller's copy: the process's memory is untouched
    np.testing.assert_array_equal(bandai._read(path)[0], P_raw[:, keep])
    bandai._read_once.cache_clear()
    P2, names2 = bandai._read(path)  # from the saved file
    np.testing.assert_array_equal(P2, P_raw[:, keep])
    assert names2 == names
    saved[0].write_bytes(b"PK\x03\x04 truncated")  # unreadable: parsed again, saved again
    bandai._read_once.cache_clear()
    np.testing.assert_array_equal(bandai._read(path)[0], P_raw[:, keep])
    with np.load(saved[0]) as z:
        np.testing.assert_array_equal(z["positions"], P_raw[:, keep])
    for junk in ("bare", "other joints"):  # either is a miss: parsed again
        with saved[0].open("wb") as fh:
            if junk == "bare":
                np.save(fh, np.zeros(3))
            else:
                np.savez(fh, positions=np.zeros((2, 3, 3)), joints=np.array(["a", "b"]))
        bandai._read_once.cache_clear()
        np.testing.assert_array_equal(bandai._read(path)[0], P_raw[:, keep])
    monkeypatch.setattr(bandai, "_READ_CODE", ("data/readers.py",))  # another reader
    bandai._read_once.cache_clear()
    bandai._read(path)
    assert len(list((tmp_path / "takes").glob("*.npz"))) == 2
    bandai._read_once.cache_clear()
