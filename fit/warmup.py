"""Every compiled kernel of the fitter made ready at once (compiled, or loaded from numba's disk cache).

Its own module because the tracker's kernels are reached through `fit.track`, which imports `fit.compiled`:
warming them from inside `fit.compiled` would make the two import each other. Benches call this before
anything they time; the first process on a machine pays the compile (reported by bench/fit_accuracy.py).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fit import compiled, compiled_calibrate
from fit.track import track_frames

__all__ = ["needs_compile", "warm_up"]


def warm_up() -> float:
    """Stage 2's solver kernels, the tracker's key-frame and fill-in kernels (a 24-frame walk of a toy body) and
    stage 1's kernels; returns the seconds it took."""
    from fit.config import FitConfig
    from fit.prior import default_pose_prior

    t0 = time.perf_counter()
    compiled.warm_up()
    rig = compiled.toy_rig()[3]
    T = 24
    R = np.broadcast_to(np.eye(3), (T, rig.num_joints, 3, 3)).copy()
    tr = np.zeros((T, 3))
    tr[:, 0] = np.linspace(0.0, 0.1, T)  # a short walk: key frames and one fill-in level at least
    obs = compiled.marker_forward(rig, R, tr)
    track_frames(rig, obs, np.ones(obs.shape[:2], dtype=bool), np.arange(T) / 120.0,
                 default_pose_prior(rig.num_joints), FitConfig(), cold_ahead=True)  # both paths of the key phase
    compiled_calibrate.warm_up()
    return time.perf_counter() - t0


def needs_compile() -> bool:
    """True when numba has no disk cache of some fitter kernel yet, stage 1's included (first run on this
    machine, or after the code changed location): the next fit then compiles for a minute or two before it
    shows progress, which the commands say up front so that the silence is not mistaken for a hang."""
    return not all(Path(k._cache._cache_file._index_path).exists()
                   for k in (*compiled.kernels(), *compiled_calibrate.kernels()))
