"""The motion library and the pose channels: signs checked on the real body model, smoothness, ballistics,
athlete variation and determinism. Fast: no C3D, only joint positions."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from simulate.athletes import sample_athletes, trial_variation
from simulate.library import SPORTS, SUBMOTIONS, static_move, trial_move
from simulate.motions import GRAVITY, Variation, realize_move
from simulate.poses import channels_to_poses, channels_to_root_rotvec

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model():
    from body.loaders import load_body_model

    return load_body_model("default", dtype=torch.float64)


def _joints(model, channels: dict, root: dict | None = None) -> dict[str, np.ndarray]:
    ch = {k: np.array([float(v)]) for k, v in channels.items()} or {"knee_l": np.array([0.0])}
    poses = channels_to_poses(ch)
    if root:
        poses[:, 0] = channels_to_root_rotvec({k: np.array([float(v)]) for k, v in root.items()})
    with torch.no_grad():
        j = model(torch.as_tensor(poses)).joints[0].numpy()
    return dict(zip(model.joint_names, j))


@pytest.mark.parametrize("channels, joint, axis, sign", [
    ({"hip_flex_l": 80}, "left_knee", 2, +1),         # hip flexion: knee forward (+Z)
    ({"hip_flex_r": 80}, "right_knee", 2, +1),
    ({"knee_l": 80}, "left_ankle", 2, -1),            # knee flexion: ankle backward
    ({"ankle_r": 40}, "right_foot", 1, -1),           # plantar flexion: toes down
    ({"spine_flex": 50}, "head", 2, +1),              # bend forward
    ({"spine_bend": 30}, "head", 0, +1),              # lean to the body's left (+X)
    ({"arm_elev_l": 170}, "left_wrist", 1, +1),       # arm overhead
    ({"arm_elev_r": 170}, "right_wrist", 1, +1),
    ({"arm_elev_l": 90, "arm_fwd_l": 90}, "left_wrist", 2, +1),   # arm forward (a punch)
    ({"arm_elev_r": 90, "arm_fwd_r": 90}, "right_wrist", 2, +1),
    ({"hip_abd_l": 40}, "left_ankle", 0, +1),         # leg out to the left
    ({"hip_abd_r": 40}, "right_ankle", 0, -1),
])
def test_channel_signs_on_the_default_body(model, channels, joint, axis, sign):
    rest = _joints(model, {})
    moved = _joints(model, channels)
    assert sign * (moved[joint][axis] - rest[joint][axis]) > 0.05


def test_root_pitch_is_a_forward_somersault_and_mirror_symmetry(model):
    head = _joints(model, {}, {"pitch": 90})["head"] - _joints(model, {}, {"pitch": 90})["pelvis"]
    assert head[2] > 0.3 and abs(head[1]) < 0.15          # head toward +Z after a quarter somersault
    left = _joints(model, {"hip_flex_l": 60, "arm_elev_l": 150, "arm_fwd_l": 40, "elbow_l": 50})
    right = _joints(model, {"hip_flex_r": 60, "arm_elev_r": 150, "arm_fwd_r": 40, "elbow_r": 50})
    for a, b in (("left_ankle", "right_ankle"), ("left_wrist", "right_wrist")):
        np.testing.assert_allclose(left[a] * [-1, 1, 1], right[b], atol=0.02)


@pytest.mark.parametrize("sport", SPORTS)
def test_moves_are_smooth_cover_all_frames_and_use_the_taxonomy(sport):
    rng = np.random.default_rng(1)
    for i in range(4):
        move = trial_move(sport, i, rng)
        clip = realize_move(move, 120.0, Variation(noise_deg=3.0, key_jitter_deg=2.0), rng)
        T = clip.num_frames
        assert clip.phases[0][1] == 0 and clip.phases[-1][2] == T
        assert all(a[2] == b[1] for a, b in zip(clip.phases, clip.phases[1:]))
        assert {p[0] for p in clip.phases} <= set(SUBMOTIONS[sport])
        poses = channels_to_poses(clip.channels)
        # No pops: joint rotations change by less than 12 degrees per frame at 120 Hz (closing a tuck: ~9).
        from scipy.spatial.transform import Rotation
        r = Rotation.from_rotvec(poses.reshape(-1, 3)).as_matrix().reshape(T, 24, 3, 3)
        rel = np.einsum("tjab,tjac->tjbc", r[:-1], r[1:])
        ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)))
        assert ang.max() < 12.0, (move.name, ang.max())
        assert all(np.all(np.isfinite(v)) and v.shape == (T,) for v in clip.channels.values())


def test_flight_is_ballistic():
    rng = np.random.default_rng(0)
    clip = realize_move(trial_move("diving", 0, rng), 120.0)
    y = clip.channels["py"][clip.airborne]
    acc = np.diff(y, 2) * 120.0 ** 2
    np.testing.assert_allclose(np.median(acc), -GRAVITY, rtol=0.05)
    assert np.percentile(np.abs(acc + GRAVITY), 90) < 1.0
    # head-first entry: pitch ends at 180 (mod 360)
    assert abs(((clip.channels["pitch"][-1] - 180) + 180) % 360 - 180) < 15


def test_athletes_vary_and_are_reproducible(model):
    def height(b):
        return float(model.height(torch.as_tensor(b)))

    a = sample_athletes(6, "diving", model.num_betas, height, np.random.default_rng(3))
    b = sample_athletes(6, "diving", model.num_betas, height, np.random.default_rng(3))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.betas, y.betas)
    heights = np.array([x.height_m for x in a])
    assert 1.45 < heights.min() and heights.max() < 1.95 and heights.std() > 0.02
    for x in a:
        assert abs(height(x.betas) - x.height_m) < 1e-3
    # Two athletes doing the same dive produce different poses (PCA has variance to find) ...
    move = trial_move("diving", 0, np.random.default_rng(0))
    p = [channels_to_poses(realize_move(move, 120.0, trial_variation(x, len(move.segments), np.random.default_rng(5)),
                                        np.random.default_rng(5)).channels) for x in a[:2]]
    T = min(len(p[0]), len(p[1]))
    assert np.abs(p[0][:T] - p[1][:T]).mean() > 0.02
    # ... and the static trial stays still.
    clip = realize_move(static_move(), 120.0, trial_variation(a[0], 1, np.random.default_rng(0), still=True))
    poses = channels_to_poses(clip.channels)
    assert np.abs(np.diff(poses, axis=0)).max() < 0.01
