"""Shared test fixtures: where ../shared/ lives and the rule that CI fails (not skips) without it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
C3D_DIR = SHARED / "data" / "c3d"
SMES_DIR = SHARED / "data" / "smes"


def require_shared(path: Path) -> Path:
    """Return `path`; skip when it is missing locally, fail when CI=true (CI must have ../shared)."""
    if not path.exists():
        msg = f"shared test data missing: {path}"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + " (CI=true: tests that need ../shared/ must not skip)")
        pytest.skip(msg)
    return path


@pytest.fixture
def c3d_dir() -> Path:
    return require_shared(C3D_DIR)


@pytest.fixture
def smes_dir() -> Path:
    return require_shared(SMES_DIR)
