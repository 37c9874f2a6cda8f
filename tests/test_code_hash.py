"""Caches are keyed by the code that makes what they hold, not only by configuration."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import nnrls.data.directory as directory
import nnrls.training as training
from nnrls.data.directory import TRAINING_CODE, code_hash
from nnrls.training import PAPER_CONFIG, cache_path


def test_a_changed_training_file_is_a_new_cache_key(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    S, X = np.zeros((4, 9)), np.zeros((4, 9))
    before = cache_path(S, X, PAPER_CONFIG, name="m", cache=tmp_path)
    # a copy of the package's training code with one function changed
    root = tmp_path / "pkg"
    for name in TRAINING_CODE:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(Path(training.__file__).parent / name, root / name)
    (root / "data").mkdir(exist_ok=True)
    assert code_hash.__wrapped__(*TRAINING_CODE) == code_hash()
    (root / "training.py").write_text((root / "training.py").read_text() + "\n# changed\n")
    monkeypatch.setattr(directory, "__file__", str(root / "data" / "directory.py"))
    code_hash.cache_clear()
    try:
        after = cache_path(S, X, PAPER_CONFIG, name="m", cache=tmp_path)
    finally:
        monkeypatch.undo()
        code_hash.cache_clear()
    assert before != after
    assert cache_path(S, X, PAPER_CONFIG, name="m", cache=tmp_path) == before
