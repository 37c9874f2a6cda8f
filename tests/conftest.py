"""Shared pytest configuration: data-directory handling for tests that need real files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


def require_data_dir() -> Path:
    """Return the data directory, or skip (fail under NNRLS_REQUIRE_DATA=1)."""
    root = os.environ.get("NNRLS_DATA")
    path = Path(root) if root else None
    if path is None or not path.is_dir():
        msg = f"real data not found (NNRLS_DATA={root!r}); set NNRLS_DATA=../shared/data"
        if os.environ.get("NNRLS_REQUIRE_DATA") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture
def data_dir() -> Path:
    return require_data_dir()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
