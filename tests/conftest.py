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


@pytest.fixture(scope="session")
def pinhole_board_views():
    """(BoardSpec, K, [12 grey uint8 views of the board]) through a pinhole camera (640x480, f 600 px, centred,
    no distortion: the camera VTK can render, so the same one films the capture tests' "day"). Rendered once
    per session; used by the capture and the pairs tests."""
    import numpy as np

    from capture.calibration import BoardSpec
    from capture.synthetic import camera_rays, random_board_poses, render_board_view

    size = (640, 480)
    K = np.array([[600.0, 0, size[0] / 2 - 0.5], [0, 600.0, size[1] / 2 - 0.5], [0, 0, 1]])
    spec = BoardSpec.parse("7x5:0.04:0.03:DICT_5X5_100")
    rng = np.random.default_rng(11)
    rays = camera_rays(K, np.zeros(5), size, 2)
    views = [render_board_view(spec, K, np.zeros(5), size, r, t, rng=rng, rays=rays).image
             for r, t in random_board_poses(spec, K, size, 12, rng)]
    return spec, K, views


class CallStopped(Exception):
    """Raised in place of a library call that `stop_at` replaced: the command under test stopped right there."""


@pytest.fixture
def stop_at(monkeypatch):
    """stop_at(owner, name) -> calls: `owner.name` becomes a fake that appends each call's keyword arguments (a
    dict) to `calls` and raises `stop_at.Stopped`, so a command test checks what the command would have passed."""
    def install(owner, name: str) -> list[dict]:
        calls: list[dict] = []

        def fake(*args, **kwargs):
            calls.append(kwargs)
            raise CallStopped(name)

        monkeypatch.setattr(owner, name, fake)
        return calls

    install.Stopped = CallStopped
    return install


# A generous bound on a starting cluster's workers: two CPU-bound jobs beside the suite slow a worker's start
# (it imports the project) far past distributed's defaults.
CLUSTER_WAIT_S = 900


@pytest.fixture(scope="module")
def dask_client():
    """A real Dask client on a 2-process LocalCluster shared by one test module."""
    from core.cluster import local_client

    with local_client(2, CLUSTER_WAIT_S) as c:
        yield c


@pytest.fixture
def fresh_dask_client():
    """A 2-process LocalCluster of its own for one test: cold workers with nothing in memory. A new cluster
    rather than Client.restart: beside two CPU-bound jobs a restart's nannies did not bring the workers back."""
    from core.cluster import local_client

    with local_client(2, CLUSTER_WAIT_S) as c:
        yield c
