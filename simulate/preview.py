"""Contact sheets of simulated trials: the true body mesh with its markers at chosen frames (to look at).

`render_contact_sheet(truth, model, path)` renders a few frames of every sub-motion off screen (pyvista over
EGL, via `body.render`) from the athlete's left side and from the front, and writes one PNG grid with the
sub-motion name and frame under each picture.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["pick_frames", "render_contact_sheet"]


def pick_frames(submotions, per_submotion: int = 3) -> list[tuple[str, int]]:
    """(label, frame) at evenly spaced points inside each sub-motion (start, middle, end by default)."""
    out = []
    for label, a, b in submotions:
        for f in np.linspace(a, b, per_submotion).round().astype(int):
            out.append((label, int(f)))
    return out


def render_contact_sheet(truth, model, path: str | Path, per_submotion: int = 3, views: tuple[str, ...] = ("side",),
                         window: tuple[int, int] = (360, 480)) -> Path:
    """Render the truth's body and true markers at `pick_frames` frames into one PNG at `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from scipy.spatial.transform import Rotation

    from body.render import OffscreenRenderer, PointSet, View
    from core.atomic import atomic_path

    picks = pick_frames(truth.submotions, per_submotion)
    frames = np.array([f for _, f in picks])
    with torch.no_grad():
        out = model(torch.as_tensor(truth.poses[frames], dtype=model.dtype),
                    torch.as_tensor(np.broadcast_to(truth.betas, (len(frames), truth.betas.shape[0])).copy(),
                                    dtype=model.dtype),
                    torch.as_tensor(truth.trans[frames], dtype=model.dtype))
    verts = out.vertices.double().numpy()
    R0 = Rotation.from_rotvec(truth.poses[0, 0]).as_matrix()
    left = R0[:, 0] * np.array([1.0, 0.0, 1.0])
    fwd = R0[:, 2] * np.array([1.0, 0.0, 1.0])
    dirs = {"side": left / np.linalg.norm(left) + [0, 0.1, 0], "front": fwd / np.linalg.norm(fwd) + [0, 0.1, 0]}
    images = []
    with OffscreenRenderer(np.asarray(model.faces.cpu()), window_size=window) as r:
        for v in views:
            for (label, f), vv in zip(picks, verts):
                img = r.render(vv, [PointSet(truth.markers_true[f], "red", 0.012)],
                               View(direction=tuple(dirs[v]), distance=5.6), focus=truth.joints[f, 0])
                images.append((f"{label} f{f} ({v})", img))
    cols = min(len(picks), 6)
    rows = int(np.ceil(len(images) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 3.0 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (title, img) in zip(axes.ravel(), images):
        ax.imshow(img)
        ax.set_title(title, fontsize=8)
    fig.suptitle(f"{truth.trial}: {truth.move}", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)
    return path
