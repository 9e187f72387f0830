"""The compiled solver (fit.compiled, numba) against the numpy reference (fit.solver) on the same inputs."""
from __future__ import annotations

import tempfile

import numpy as np
import pytest

from body.kinematics import BodyShape, build_marker_rig
from body.loaders import load_body_arrays
from body.rotations import rotmat_to_rotvec, rotvec_to_rotmat
from body.testing import make_toy_smpl_arrays
from core.errors import UserInputError
from fit import compiled, solver
from fit.config import FitConfig
from fit.prior import default_pose_prior
from simulate.synthetic_trial import plausible_layout


def _problem(model_name: str, B: int = 48, seed: int = 0):
    """A rig and B noisy frames: 15 % markers missing, 5 % outliers (20 cm), a joint near pi, knees past limits."""
    model = load_body_arrays("default") if model_name == "default" else make_toy_smpl_arrays(num_betas=4)
    shape = BodyShape.from_model(model)
    rng = np.random.default_rng(seed)
    ids = plausible_layout(model) if model_name == "default" else np.arange(0, model.num_vertices, 7)[:30]
    betas = rng.normal(size=shape.num_betas) * 0.5
    rig = build_marker_rig(shape, betas, ids, shape.rest_vertices(betas, ids))
    J, M = rig.num_joints, rig.num_markers
    th = rng.normal(size=(B, J, 3)) * 0.3
    th[:4, 3] = [3.1, 0.0, 0.0]                     # near pi: the quaternion branch of the log
    if J > 5:
        th[4:8, 4] = [-0.8, 0.0, 0.0]               # a knee past its limit: the hinge is active
    tt = rng.normal(size=(B, 3))
    obs = rig.forward(rotvec_to_rotmat(th), tt) + rng.normal(size=(B, rig.num_markers, 3)) * 0.003
    vis = rng.random((B, M)) > 0.15
    vis[8, 3:] = False                              # a frame with only three markers
    obs[rng.random((B, M)) < 0.05] += 0.2
    obs[~vis] = np.nan
    R0 = rotvec_to_rotmat(th + rng.normal(size=th.shape) * 0.1)
    t0 = tt + 0.02
    sig_rot = rng.uniform(0.05, 0.2, (B, J))        # per joint, as the tracker gives it
    pred = solver.Prediction(rotvec_to_rotmat(th + 0.05), tt + 0.01, sig_rot, rng.uniform(0.01, 0.05, B))
    pred1 = solver.Prediction(pred.R, pred.trans, sig_rot[:, 0], pred.sig_trans)  # per frame
    return rig, R0, t0, obs, vis, default_pose_prior(J), pred, pred1, rng.uniform(1.0, 3.0, B)


def _cost(rig, R, t, obs, vis, prior, cfg, pred, stiff):
    """The numpy reference's cost at (R, t) with unit data weights."""
    B = len(R)
    x = rig.forward(R, t)
    obs0 = np.where(vis[..., None], obs, 0.0)
    return solver._cost_at(x, R, t, obs0, vis, vis.astype(np.float64), solver._sub(prior), cfg,
                           np.ones(B) if stiff is None else stiff, pred)[0]


@pytest.mark.parametrize("model_name", ["default", "toy"])
def test_compiled_solver_agrees_with_numpy(model_name):
    rig, R0, t0, obs, vis, prior, pred, pred1, stiff = _problem(model_name)
    cfg = FitConfig()
    cases = [dict(), dict(pred=pred, stiff=stiff), dict(pred=pred1), dict(robust=False), dict(robust=False, pred=pred)]
    for kw in cases:
        for iters in (1, 4, 12):
            Ra, ta = solver.solve_frames(rig, R0, t0, obs, vis, prior, cfg, iters, **kw)
            Rb, tb = compiled.solve_frames(rig, R0, t0, obs, vis, prior, cfg, iters, **kw)
            rot = np.abs(rotmat_to_rotvec(np.swapaxes(Ra, -1, -2) @ Rb)).max()
            assert rot < 1e-6, (model_name, list(kw), iters, rot)
            assert np.abs(ta - tb).max() < 1e-6
            p, s = kw.get("pred"), kw.get("stiff")
            ca, cb = _cost(rig, Ra, ta, obs, vis, prior, cfg, p, s), _cost(rig, Rb, tb, obs, vis, prior, cfg, p, s)
            # 1e-9 relative while every accept/reject decision is clear-cut; after a dozen iterations a
            # converged frame may take or refuse a last ~1e-9 rad step on a near tie (the two solve the damped
            # system by LU and by Cholesky: different last bits), which moves its cost by a few 1e-9
            tol = 1e-9 if iters <= 4 else 1e-8
            assert np.all(np.abs(ca - cb) <= tol * np.abs(ca)), (model_name, list(kw), iters)
    # the solve moved the frames (a no-op would agree too)
    assert np.abs(rotmat_to_rotvec(np.swapaxes(R0, -1, -2) @ Rb)).max() > 0.05


def test_compiled_cost_and_forward_match_the_reference():
    rig, R0, t0, obs, vis, prior, pred, _, stiff = _problem("toy", B=16)
    cfg = FitConfig()
    assert np.allclose(compiled.marker_forward(rig, R0, t0), rig.forward(R0, t0), rtol=0, atol=1e-12)
    res = np.nan_to_num(solver.marker_residuals(rig, R0, t0, obs, vis))
    w = solver.robust_weights(res, vis, cfg.robust_sigma_m)
    x = rig.forward(R0, t0)
    ref = solver._cost_at(x, R0, t0, np.where(vis[..., None], obs, 0.0), vis, w, solver._sub(prior), cfg, stiff, pred)[0]
    got = compiled.frame_costs(rig, R0, t0, obs, vis, w, prior, cfg, pred=pred, stiff=stiff)
    assert np.allclose(got, ref, rtol=1e-12, atol=0)
    ref_rc = (np.minimum(res, 0.05) ** 2 * vis).sum(axis=1) / np.maximum(vis.sum(axis=1), 1)
    assert np.allclose(compiled.robust_cost(rig, R0, t0, obs, vis), ref_rc, rtol=1e-12, atol=0)


def test_compiled_solver_is_the_same_on_any_thread_count_and_batch_split():
    # every frame's arithmetic is fixed: one thread or two, serial kernel or parallel, frame alone or in a batch
    rig, R0, t0, obs, vis, prior, pred, _, stiff = _problem("toy", B=compiled.PARALLEL_MIN_FRAMES + 6)
    cfg = FitConfig()
    runs = []
    for n in (1, 2):
        compiled.set_threads(n)
        runs.append(compiled.solve_frames(rig, R0, t0, obs, vis, prior, cfg, 5, pred=pred, stiff=stiff))
    compiled.set_threads(2)
    part = compiled.solve_frames(rig, R0[:5], t0[:5], obs[:5], vis[:5], prior, cfg, 5,
                                 pred=solver.Prediction(pred.R[:5], pred.trans[:5], pred.sig_rot[:5],
                                                        pred.sig_trans[:5]), stiff=stiff[:5])
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert np.array_equal(part[0], runs[0][0][:5]) and np.array_equal(part[1], runs[0][1][:5])


def _toy_walk(frames: int, noise_m: float, seed: int):
    """(rig on the template, obs (T, M, 3), vis (T, M), times (T,), prior) of a synthetic toy-body trial."""
    from simulate.synthetic_trial import make_synthetic_trial

    toy = make_toy_smpl_arrays(num_betas=4)
    st = make_synthetic_trial(toy, frames=frames, noise_m=noise_m, seed=seed)
    shape = BodyShape.from_model(toy)
    ids = np.asarray(st.vertex_ids, np.int64)
    betas = np.zeros(shape.num_betas)
    rig = build_marker_rig(shape, betas, ids, shape.rest_vertices(betas, ids))
    return rig, st.trial.markers, ~st.trial.missing, st.trial.times, default_pose_prior(toy.num_joints)


def test_track_frames_with_either_solver_gives_the_same_fit():
    from fit.track import track_frames

    rig, obs, vis, times, prior = _toy_walk(80, 0.001, 3)
    out = [track_frames(rig, obs, vis, times, prior, FitConfig(solver=s)) for s in ("numpy", "compiled")]
    assert np.array_equal(out[0].valid, out[1].valid)
    v = out[0].valid
    rot = np.abs(rotmat_to_rotvec(np.swapaxes(out[0].R[v], -1, -2) @ out[1].R[v])).max()
    assert rot < 1e-6 and np.abs(out[0].trans[v] - out[1].trans[v]).max() < 1e-6


@pytest.mark.parametrize("lost_mm", [0.0, 20.0])
def test_cold_starts_solved_ahead_give_the_same_track(lost_mm):
    """cold_ahead (stage 1's quick track) solves every key's cold start first, side by side: bitwise the same
    track, whether every key is lost (lost_mm 0) or few are (the default)."""
    from fit.track import track_frames

    rig, obs, vis, times, prior = _toy_walk(120, 0.002, 4)
    cfg = FitConfig(lost_mm=lost_mm, segment_keys=4)   # 16 keys in 4 segments, each cold-started
    out = [track_frames(rig, obs, vis, times, prior, cfg, cold_ahead=a) for a in (False, True)]
    assert out[0].valid.all()
    assert np.array_equal(out[0].R, out[1].R) and np.array_equal(out[0].trans, out[1].trans)


def test_solver_is_a_config_choice_outside_the_fit_identity():
    assert FitConfig().solver == "compiled" and FitConfig(solver="numpy").solver == "numpy"
    with pytest.raises(UserInputError, match="solver must be one of compiled, numpy"):
        FitConfig(solver="cuda")
    # the two solvers agree to 1e-6 rad: a fit stored by one is not recomputed for the other
    assert FitConfig(solver="numpy").identity() == FitConfig().identity()
    assert "solver" not in FitConfig().identity()


def test_an_old_fit_config_with_device_still_loads():
    # fits stored before --device was removed carry "device": "cpu"; their identity had no device in it
    old = {k: v for k, v in FitConfig().to_dict().items() if k != "solver"}
    old["device"] = "cpu"
    cfg = FitConfig.from_dict(old)
    assert cfg == FitConfig()
    assert cfg.identity() == {k: v for k, v in old.items() if k != "device"}
    with pytest.raises(UserInputError, match="unknown keys"):
        FitConfig.from_dict({**old, "devices": "cpu"})


def test_kernel_cache_falls_back_to_the_temp_folder_only_when_numba_has_nowhere_to_write(tmp_path):
    here, user = tmp_path / "site-packages" / "fit", tmp_path / "home" / ".cache" / "numba"
    assert compiled.fallback_cache_dir("", here, user, writable=lambda d: True) is None       # beside the code
    assert compiled.fallback_cache_dir("", here, user, writable=lambda d: d == user) is None  # numba's user cache
    assert compiled.fallback_cache_dir("/given", here, user, writable=lambda d: False) is None  # NUMBA_CACHE_DIR
    got = compiled.fallback_cache_dir("", here, user, writable=lambda d: False)
    assert got is not None and got.startswith(tempfile.gettempdir()) and "sportscap-numba" in got
