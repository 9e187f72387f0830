"""The fit is bit-identical across processes: nothing may depend on Python's per-process string/bytes hash."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# A small fit of a synthetic trial; prints sha256 of poses, betas and trans bytes.
SCRIPT = """
import hashlib, numpy as np, torch
torch.set_num_threads(1)
from body.markers import MarkerLayout
from body.testing import make_toy_smpl_arrays
from fit import FitConfig, fit_trials
from simulate.synthetic_trial import make_synthetic_trial
toy = make_toy_smpl_arrays(num_betas=4)
st = make_synthetic_trial(toy, frames=60, noise_m=0.001, seed=3)
ids = np.asarray(st.vertex_ids, np.int64)
lay = MarkerLayout("toy", tuple(st.trial.labels), ids, np.full(len(ids), 0.0095), ("",) * len(ids),
                   toy.model_id, toy.digest)
(f,) = fit_trials(toy, [st.trial], lay, FitConfig(calib_frames=8, calib_iters=2, anneal=(1.0,), chunk_frames=60))
print(*(hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest() for a in (f.poses, f.betas, f.trans)))
"""


def _run_all(seeds):
    procs = []
    for seed in seeds:  # concurrently: the imports dominate
        env = {**os.environ, "PYTHONHASHSEED": str(seed), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        procs.append(subprocess.Popen([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-2000:]
        outs.append(out.split())
    return outs


def test_fit_is_bitwise_equal_under_different_hash_seeds():
    a, b = _run_all((1, 2))
    assert len(a) == 3
    assert a == b, "poses/betas/trans differ between PYTHONHASHSEED=1 and =2"
