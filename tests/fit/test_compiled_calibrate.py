"""Stage 1's compiled kernels (fit.compiled_calibrate) against the numpy reference path of fit.calibrate."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from body.kinematics import BodyShape, build_marker_rig, vertex_normals
from body.markers import MarkerLayout
from body.rotations import rotmat_to_rotvec, rotvec_to_rotmat
from body.testing import make_toy_smpl_arrays
from fit import calibrate, compiled_calibrate as cc
from fit.calibrate import CalibrationInput, calibrate_subject
from fit.compiled import elimination
from fit.config import FitConfig
from fit.prior import default_pose_prior
from fit.solver import _sub
from fit.track import track_frames
from simulate.synthetic_trial import make_synthetic_trial

FAST = FitConfig(calib_frames=10, calib_iters=3, anneal=(1.0, 0.25))


@pytest.fixture(scope="module")
def toy():
    return make_toy_smpl_arrays(num_betas=4)


def _inputs(toy, seed=3):
    st = make_synthetic_trial(toy, frames=120, noise_m=0.002, seed=seed)
    M = len(st.vertex_ids)
    lay = MarkerLayout("toy", st.trial.labels, st.vertex_ids, np.full(M, 0.0095), ("",) * M, toy.model_id, toy.digest)
    vis = ~st.trial.missing
    vis[5:9, :3] = False                                     # a few gaps
    obs = np.where(vis[..., None], st.trial.markers, np.nan)
    obs[20, 4] += 0.15                                       # an outlier: the robust weights matter
    return st, lay, [CalibrationInput(obs, vis, st.trial.times)]


def test_compiled_stage1_agrees_with_the_numpy_reference(toy, monkeypatch):
    st, lay, inp = _inputs(toy)
    shape = BodyShape.from_model(toy, FAST.num_betas)
    prior = default_pose_prior()
    # the same quick track for both (the stage-2 solvers agree to 1e-6 rad, not to the last bit): this test is
    # about the Gauss-Newton iterations
    monkeypatch.setattr(calibrate, "track_frames", lambda rig, o, v, t, p, c, **kw: track_frames(
        rig, o, v, t, p, dataclasses.replace(c, solver="compiled"), **kw))
    out = {s: calibrate_subject(shape, inp, lay.labels, lay.vertex_ids, lay.offsets_m, prior,
                                dataclasses.replace(FAST, solver=s)) for s in ("numpy", "compiled")}
    a, b = out["numpy"], out["compiled"]
    assert a.frames == b.frames
    np.testing.assert_array_equal(a.anchors, b.anchors)
    # The analytic global Jacobian equals the reference's central differences up to their rounding
    # (~1e-16 / 2e-3 per entry: the markers are affine in betas and placement), and the Schur step is solved
    # by Cholesky instead of LU: 6 iterations agree to ~1e-10 in betas and ~1e-12 m in the marker points.
    assert np.abs(a.betas - b.betas).max() < 1e-8
    assert np.abs(a.points - b.points).max() < 1e-10
    assert np.abs(a.skin_m - b.skin_m).max() < 1e-10
    assert np.abs(a.drift_m - b.drift_m).max() < 1e-10
    assert abs(a.residual_mm - b.residual_mm) <= 1e-9 * a.residual_mm
    # and the calibration moved away from the template (a no-op would agree too)
    assert np.abs(b.betas).max() > 0.05


def test_compiled_cost_matches_the_reference_formula(toy):
    st, lay, inp = _inputs(toy)
    shape = BodyShape.from_model(toy)
    rng = np.random.default_rng(0)
    betas = rng.normal(size=shape.num_betas) * 0.3
    ids = np.asarray(lay.vertex_ids)
    rig = build_marker_rig(shape, betas, ids, shape.rest_vertices(betas, ids))
    F, J, M = 8, rig.num_joints, rig.num_markers
    R = rotvec_to_rotmat(rng.normal(size=(F, J, 3)) * 0.4)
    tr = rng.normal(size=(F, 3))
    obs0 = rig.forward(R, tr) + rng.normal(size=(F, M, 3)) * 0.01
    vis = rng.random((F, M)) > 0.2
    obs0 = np.where(vis[..., None], obs0, 0.0)
    w = rng.uniform(0.1, 1.0, (F, M)) * vis
    prior, cfg, a = default_pose_prior(J), FitConfig(), 0.5
    got = cc.costs(cc.layout(rig), rig, R, tr, obs0, vis, w, prior, cfg, a)
    r = np.where(vis[..., None], rig.forward(R, tr) - obs0, 0.0)
    sub = _sub(prior)
    d = rotmat_to_rotvec(R)[:, 1:] - sub.mean
    want = (np.einsum("fm,fmc,fmc->f", w / cfg.data_sigma_m ** 2, r, r)
            + a * cfg.pose_prior_weight * np.einsum("fji,jik,fjk->f", d, sub.precision, d))
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_compiled_system_matches_finite_differences(toy):
    """The global blocks from the analytic Jacobian equal those from central differences of the forward pass."""
    st, lay, inp = _inputs(toy)
    shape = BodyShape.from_model(toy)
    S = shape.num_betas
    rng = np.random.default_rng(1)
    betas = rng.normal(size=S) * 0.3
    ids = np.asarray(lay.vertex_ids)
    M = len(ids)
    normals = shape.vertex_normals(betas)
    basis = calibrate._tangent_basis(normals[ids])
    cols = np.concatenate([basis, normals[ids][:, :, None]], axis=2)
    skin = np.full(M, 0.0095)

    def points(b, t):
        return shape.rest_vertices(b, ids) + np.einsum("mct,mt->mc", basis, t[:, :2]) + (skin + t[:, 2])[:, None] * normals[ids]

    tang = rng.normal(size=(M, 3)) * 0.003
    rig = build_marker_rig(shape, betas, ids, points(betas, tang))
    F, J = 4, rig.num_joints
    R = rotvec_to_rotmat(rng.normal(size=(F, J, 3)) * 0.4)
    tr = rng.normal(size=(F, 3))
    vis = np.ones((F, M), dtype=bool)
    obs0 = rig.forward(R, tr) + rng.normal(size=(F, M, 3)) * 0.005
    sd = np.asarray(toy.shapedirs)[ids, :, :S]
    H, g, r, w, Hug, Hgg, gg = cc.system(cc.layout(rig), rig, R, tr, obs0, vis, sd, cols, shape.joints_dirs,
                                         default_pose_prior(J), FitConfig(), 1.0)
    # central differences of the markers w.r.t. betas and each marker's placement
    Jg = np.zeros((F, M, 3, S + 3 * M))
    for s in range(S):
        e = np.zeros(S)
        e[s] = 1e-3
        xs = [dataclasses.replace(rig, rest_joints=shape.rest_joints(betas + k * e),
                                  points=points(betas + k * e, tang)).forward(R, tr) for k in (1.0, -1.0)]
        Jg[..., s] = (xs[0] - xs[1]) / 2e-3
    for c in range(3):
        e = np.zeros((M, 3))
        e[:, c] = 1e-4
        xs = [dataclasses.replace(rig, points=points(betas, tang + k * e)).forward(R, tr) for k in (1.0, -1.0)]
        Jg[:, np.arange(M), :, S + 3 * np.arange(M) + c] = np.swapaxes((xs[0] - xs[1]) / 2e-4, 0, 1)
    wd = np.repeat(w / FitConfig().data_sigma_m ** 2, 3, axis=1)[..., None]
    Jg = Jg.reshape(F, 3 * M, -1)
    want_Hgg = (Jg * wd).reshape(-1, Jg.shape[2]).T @ Jg.reshape(-1, Jg.shape[2])
    want_gg = (Jg * wd).reshape(-1, Jg.shape[2]).T @ r.reshape(-1)
    np.testing.assert_allclose(Hgg, want_Hgg, rtol=1e-8, atol=1e-8 * np.abs(want_Hgg).max())
    np.testing.assert_allclose(gg, want_gg, rtol=1e-8, atol=1e-8 * np.abs(want_gg).max())
    assert np.abs(Hug).max() > 0 and np.all(np.linalg.eigvalsh(H + 1e-9 * np.eye(H.shape[1])) > 0)


def test_schur_step_and_normals_match_numpy(toy):
    rng = np.random.default_rng(2)
    F, n, G = 5, 12, 7
    Jm = rng.normal(size=(F, 20, n))
    Hf = np.einsum("fki,fkj->fij", Jm, Jm) + 0.1 * np.eye(n)
    Hug = rng.normal(size=(F, n, G))
    g = rng.normal(size=(F, n))
    A = 50.0 * np.eye(G) + 0.1
    gg = rng.normal(size=G)
    order = rng.permutation(n // 3)                            # any order of whole 3-blocks: the same step
    dense = elimination((3 * order[:, None] + np.arange(3)).ravel(), np.ones((n // 3, n // 3), dtype=bool))
    dg, du = cc.schur_step(Hf, g, Hug, A, gg, dense)
    # the full system [Hf Hug; Hug^T A] [du; dg] = -[g; gg], solved densely
    N = F * n + G
    K = np.zeros((N, N))
    for f in range(F):
        K[f * n:(f + 1) * n, f * n:(f + 1) * n] = Hf[f]
        K[f * n:(f + 1) * n, F * n:] = Hug[f]
        K[F * n:, f * n:(f + 1) * n] = Hug[f].T
    K[F * n:, F * n:] = A
    x = -np.linalg.solve(K, np.concatenate([g.ravel(), gg]))
    np.testing.assert_allclose(du.ravel(), x[:F * n], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(dg, x[F * n:], rtol=1e-9, atol=1e-12)
    bad = Hf.copy()
    bad[0] = -np.eye(n)
    assert cc.schur_step(bad, g, Hug, A, gg, dense) is None       # not positive definite: the caller's LU path
    v = BodyShape.from_model(toy).rest_vertices(rng.normal(size=toy.num_betas) * 0.5)
    np.testing.assert_allclose(cc.vertex_normals(v, toy.faces), vertex_normals(v, toy.faces), rtol=0, atol=1e-14)
