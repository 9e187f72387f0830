"""AMASS round trip of `sportscap fit export`: how far the joints an AMASS user rebuilds lie from the fit's.

A real CMU trial (shared data `cmu/135_02.c3d`, cut to --frames) is ingested, fitted with the built-in body
model and exported with `sportscap fit export --out x.npz` (and `--out x.c3d`). The npz is then read the way
AMASS users read one: `poses[:, :66]` (root + 21 body joints; SMPL-H's hands and SMPL's joints 22/23 left
at zero), `trans`, `betas`, `mocap_framerate`, a Z-up world; SMPL forward kinematics (plain numpy and
scipy, not sportscap's code) with the same body model. Printed: the max / mean distance (m) of those joints
to the fit's own joints rotated into the Z-up world (x stays, y -> z, z -> -y), over valid frames; the keys
AMASS tools read; and whether the virtual-marker C3D keeps the trial's own labels (CMU LFWT, not LASI).

    python bench/amass_roundtrip.py              # 600 frames (about a minute on the 2-core lab machine)
    python bench/amass_roundtrip.py --frames 240
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
CMU = REPO.parent / "shared" / "data" / "c3d" / "cmu" / "135_02.c3d"
Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Y-up -> Z-up: x stays, y -> z, z -> -y


def amass_user_joints(npz: Path, arrays) -> tuple[np.ndarray, float, dict]:
    """Joints (T, 24, 3) as an AMASS user rebuilds them from the file, plus its frame rate and plain keys."""
    from scipy.spatial.transform import Rotation

    with np.load(npz, allow_pickle=False) as d:
        poses, trans, betas = d["poses"], d["trans"], d["betas"]
        fps = float(d["mocap_framerate"])
        plain = {k: (d[k].item() if d[k].ndim == 0 else d[k].shape) for k in d.files
                 if k in ("poses", "trans", "betas", "gender", "mocap_framerate", "mocap_frame_rate",
                          "surface_model_type")}
    T = len(poses)
    pose72 = np.concatenate([poses[:, :66], np.zeros((T, 6))], axis=1).reshape(T, 24, 3)
    S = len(betas)
    rest = arrays.J_regressor @ (arrays.v_template + arrays.shapedirs[:, :, :S] @ betas)   # (24, 3)
    R = Rotation.from_rotvec(pose72.reshape(-1, 3)).as_matrix().reshape(T, 24, 3, 3)
    parents = arrays.parents
    Rw = np.empty_like(R)
    p = np.empty((T, 24, 3))
    for j in range(24):
        if parents[j] < 0:
            Rw[:, j], p[:, j] = R[:, j], rest[j]
        else:
            a = parents[j]
            Rw[:, j] = Rw[:, a] @ R[:, j]
            p[:, j] = p[:, a] + np.einsum("tij,j->ti", Rw[:, a], rest[j] - rest[a])
    return p + trans[:, None, :], fps, plain


def fit_joints_z_up(fit, arrays) -> np.ndarray:
    """The fit's own joints (T, 24, 3) from sportscap's body model (float64), rotated into Z-up; NaN rows stay."""
    import torch

    from body.model import BodyModel

    bm = BodyModel(arrays, dtype=torch.float64)
    v = fit.frame_valid
    out = np.full((fit.num_frames, 24, 3), np.nan)
    with torch.no_grad():
        o = bm(torch.as_tensor(fit.poses[v]), torch.as_tensor(fit.betas)[None].expand(int(v.sum()), -1),
               torch.as_tensor(fit.trans[v]))
    out[v] = o.joints.numpy() @ Z_UP.T
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    args = ap.parse_args(argv)

    import cli
    from body.loaders import load_body_arrays
    from body.markers.labels import split_subject
    from mocap_ingest.c3d_read import read_trial
    from mocap_ingest.c3d_write import write_c3d
    from fit.fit_io import read_fit
    from mocap_ingest.store import Store

    arrays = load_body_arrays("default")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = read_trial(CMU)
        n = min(args.frames, src.num_frames)
        cut = tmp / "135_02_cut.c3d"
        write_c3d(cut, src.markers[:n], [split_subject(r)[1] for r in src.raw_labels], src.rate_hz,
                  subject=src.subject)
        store = str(tmp / "store")
        quiet = contextlib.redirect_stdout(io.StringIO())
        with quiet:
            assert cli.main(["ingest", str(cut), "--store", store]) == 0
        with Store.open(store) as s:
            trial_id = s.trials()[0].trial_id
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert cli.main(["fit", trial_id, "--store", store, "--json"]) == 0
        import json

        fit_id = json.loads(out.getvalue())[0]["fit_id"]
        with Store.open(store) as s:
            fit = read_fit(s.fit_path(fit_id))
        npz, c3d = tmp / "fit.npz", tmp / "virtual.c3d"
        with contextlib.redirect_stdout(io.StringIO()):
            rc_npz = cli.main(["fit", "export", fit_id, "--out", str(npz), "--store", store])
            rc_c3d = cli.main(["fit", "export", fit_id, "--out", str(c3d), "--store", store])
        if rc_npz != 0:
            raise SystemExit(f"fit export --out {npz} failed (exit {rc_npz})")
        joints, fps, plain = amass_user_joints(npz, arrays)
        ref = fit_joints_z_up(fit, arrays)
        v = fit.frame_valid
        err = np.linalg.norm(joints[v] - ref[v], axis=-1)
        print(f"trial: {CMU.name} first {n} frames, {int(v.sum())} valid; body model {arrays.model_id}")
        print(f"keys: {plain}")
        print(f"AMASS-reader joints vs fit joints (Z-up): max {err.max():.3e} m, mean {err.mean():.3e} m, "
              f"frame rate read {fps:g} Hz")
        kind = "c3d" if c3d.read_bytes()[1:2] == b"\x50" else "not a C3D (magic byte differs)"
        print(f"`fit export --out virtual.c3d` (no --format): exit {rc_c3d}, file is {kind}")
        if kind != "c3d":
            with contextlib.redirect_stdout(io.StringIO()):
                cli.main(["fit", "export", fit_id, "--format", "c3d", "--out", str(c3d), "--store", store])
        if c3d.read_bytes()[1:2] == b"\x50":
            back = read_trial(c3d)
            raw = {split_subject(r)[1] for r in back.raw_labels}
            print(f"virtual C3D labels: LFWT {'present' if 'LFWT' in raw else 'absent'}, "
                  f"LASI {'present' if 'LASI' in raw else 'absent'} (the trial says LFWT)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
