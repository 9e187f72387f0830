"""The prior report: what each sub-motion's embedding space captures, and how well (paper Fig. 3 and 9).

- per space, the first three principal components shown at mean and +-1 standard deviation (meshes for
  rotation representations, skeletons for joint representations);
- cumulative explained variance of the per-sub-motion spaces vs the general space;
- held-out reconstruction error vs K (per-bin vs general at equal K);
- frame counts per sub-motion and athlete.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from body.arrays import SMPL_PARENTS
from priors.evaluate import held_out_line, in_taxonomy_order
from reports import figures
from reports.html import HtmlReport

log = logging.getLogger(__name__)

PC_STEPS = (-1.0, 0.0, 1.0)  # in standard deviations: the paper's "+-1 std" rows
PC_SIZE = (128, 176)         # (width, height) of each principal-component render: 9 in a row fit the page


@dataclass(frozen=True)
class PriorReport:
    """Where the report went: the HTML page and every image it links."""

    html: Path
    images: tuple[Path, ...]


def _pc_poses(space, m: str, n_pcs: int = 3) -> tuple[np.ndarray, list[str]]:
    """(n_pcs * 3, D) feature vectors: mean + s * sqrt(eigenvalue_k) * component_k, and captions."""
    mean, comps = space.mean(m), space.components(m)
    eig = np.asarray(space.eigenvalues(m), dtype=np.float64)
    if space.space(m).eigenvalue_kind == "scatter":
        # SMES scatter eigenvalues: scale by the largest so +-1 means "one unit of the leading spread"
        n = space.space(m).n_frames
        eig = eig / max(n - 1, 1) if n > 1 else eig / eig.max() * (np.pi / 6) ** 2
    rows, caps = [], []
    for k in range(min(n_pcs, comps.shape[0])):
        sd = float(np.sqrt(max(eig[k], 0.0)))
        for s in PC_STEPS:
            rows.append(mean + s * sd * comps[k])
            caps.append(f"PC{k + 1} {'mean' if s == 0 else f'{s:+.0f} sd'}")
    return np.asarray(rows), caps


def _render_rotation_rows(features: np.ndarray, rep_name: str, body_model, renderer) -> list[np.ndarray]:
    import torch

    n = features.shape[0]
    poses = np.zeros((n, 24, 3))
    if rep_name == "smpl_body":
        poses[:, 1:] = features.reshape(n, 23, 3)
    else:
        poses[:, :] = features.reshape(n, 24, 3)
        poses[:, 0] = 0.0  # show the body upright: global orientation is not part of the pose's shape
    dtype = body_model.v_template.dtype if hasattr(body_model, "v_template") else torch.float32
    with torch.no_grad():
        out = body_model(torch.as_tensor(poses, dtype=dtype))
    verts = out.vertices.cpu().numpy()
    from body.render import View

    view = View(direction=(0.55, 0.2, 1.0), distance=4.2)
    return [renderer.render(v, (), view, focus=0.5 * (v.min(0) + v.max(0))) for v in verts]


def _skeleton_images(features: np.ndarray, rep_name: str, size=PC_SIZE) -> list[np.ndarray]:
    plt = figures._plt()
    images = []
    for f in features:
        pts = f.reshape(-1, 24, 3)[0][:, :2] if rep_name == "joints3d" else f.reshape(-1, 24, 2)[0] * [1, -1]
        fig = plt.figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
        ax = fig.add_axes([0, 0, 1, 1])
        for j, p in enumerate(SMPL_PARENTS[1:], start=1):
            ax.plot([pts[j, 0], pts[p, 0]], [pts[j, 1], pts[p, 1]], "-", color="#345", linewidth=2)
        ax.plot(pts[:, 0], pts[:, 1], "o", color="#c33", markersize=3)
        ax.set_aspect("equal")
        ax.axis("off")
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return images


def _frame_counts(space) -> dict[str, dict[str, int]]:
    counts = space.evaluation.get("frame_counts") or {}
    if counts:
        return {m: {a: int(n) for a, n in per.items()} for m, per in counts.items()}
    # older artifacts: only per-space totals
    return {m: {"all": int(space.space(m).n_frames)} for m in space.spaces if space.space(m).n_frames > 0}


def write_prior_report(space, out_dir: str | Path, body_model=None,
                       progress: Callable[[int, int], None] | None = None, renderer=None) -> PriorReport:
    """Render the report of one EmbeddingSpace into `out_dir` (index.html + PNGs); returns what it wrote.

    body_model: a body.BodyModel for mesh renders of rotation spaces (required for those). renderer: an
    OffscreenRenderer of the body model's faces to reuse (resized here and left open).
    progress(done, total) is called after each space's principal components are rendered.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = space.representation
    page = HtmlReport(f"Prior {space.name}@{space.version} ({rep})")
    page.table(["name", "version", "representation", "dim", "body model", "digest"],
               [[space.name, space.version, rep, space.dim, space.body_model_id or "-", space.digest[:16]]])
    images: list[Path] = []

    rows = []
    for m in space.spaces:
        sp = space.space(m)
        cum = sp.cumulative_ratio
        kept = float(cum[sp.num_components - 1]) if cum is not None and np.isfinite(cum).any() else float("nan")
        rows.append([m, sp.n_frames if sp.n_frames >= 0 else "unknown", sp.num_components,
                     "-" if kept != kept else f"{100 * kept:.1f}",
                     sp.eigenvalue_kind])
    page.heading("Spaces")
    page.table(["space", "frames", "K (components)", "variance kept (%)", "eigenvalues"], rows)

    page.heading("Principal components at mean and +-1 standard deviation")
    own = False
    if rep in ("smpl_body", "smpl_full"):
        if body_model is None:
            raise ValueError("a body model is needed to render rotation spaces")
        from body.render import OffscreenRenderer

        if renderer is None:
            renderer, own = OffscreenRenderer(np.asarray(body_model.faces), window_size=PC_SIZE), True
        renderer.resize(*PC_SIZE)
    else:
        renderer = None
    try:
        for i, m in enumerate(space.spaces):
            feats, caps = _pc_poses(space, m)
            imgs = (_render_rotation_rows(feats, rep, body_model, renderer) if renderer is not None
                    else _skeleton_images(feats, rep))
            path = figures.contact_sheet(imgs, caps, cols=len(imgs), path=out / f"pcs_{m}.png",
                                         title=f"{m}: first principal components")
            images.append(path)
            page.image(path.name, f"{m}: PC1, PC2, PC3 from left to right, each at -1 sd, the mean and +1 sd")
            if progress is not None:
                progress(i + 1, len(space.spaces))
    finally:
        if own:
            renderer.close()

    series = {}
    for m in space.spaces:
        cum = space.space(m).cumulative_ratio
        if cum is not None and np.isfinite(cum).any():
            k = np.arange(1, len(cum) + 1)
            series[m] = (k, cum)
    if series:
        # the line is the share this prior was built to explain (its --variance), not a restated 0.95; none when
        # K was fixed (--components) or the spaces were imported
        shares = {space.space(m).variance_threshold for m in space.spaces}
        share = shares.pop() if len(shares) == 1 and all(np.isfinite(list(shares))) else None
        page.heading("Cumulative explained variance (per sub-motion vs general)")
        p = figures.curves(series, out / "explained_variance.png", "number of components K",
                           "cumulative share of variance (1 = all)", "cumulative explained variance", hline=share,
                           xmax=min(space.dim, 30) + 0.5)
        images.append(p)
        page.image(p.name, "dashed: the general space over all sub-motions" +
                   (f"; dotted line: {100 * share:g} % of the variance (the build's --variance)" if share else ""))
    else:
        page.heading("Cumulative explained variance")
        page.paragraph("No explained-variance plot: the spaces carry no total variance to divide by (imported SMES "
                       "spaces store scatter eigenvalues of their kept components only).", cls="warn")

    ev = space.evaluation or {}
    cmp = ev.get("per_bin_vs_general") or {}
    page.heading("Held-out reconstruction error vs K")
    if cmp:
        ks = np.asarray(ev["k"])
        units = ev.get("units", "")
        key = "bin_mm" if ev.get("mm_available") and all(c.get("bin_mm") for c in cmp.values()) else "bin"
        unit = "mm" if key == "bin_mm" else units
        series, styles = {}, {}
        for i, m in enumerate(in_taxonomy_order(ev, cmp)):
            c = cmp[m]
            series[f"{m} (own space)"] = (ks, np.asarray(c[key]))
            series[f"{m} (general)"] = (ks, np.asarray(c["general" + key[3:]]))
            # one colour per sub-motion: its own space solid, the general space on its frames dashed
            styles[f"{m} (own space)"] = {"color": f"C{i % 10}", "linestyle": "-"}
            styles[f"{m} (general)"] = {"color": f"C{i % 10}", "linestyle": "--"}
        page.paragraph(f"{held_out_line(ev)}; mean per-joint error in {unit}"
                       + (f" (through the body model; the components were chosen on the error in {units})"
                          if unit != units else ""))
        p = figures.curves(series, out / "heldout_error.png", "number of components K",
                           f"mean per-joint error ({unit})",
                           "held-out reconstruction error", styles=styles)
        images.append(p)
        page.image(p.name, "each sub-motion's own space (solid) vs the general space on its frames (dashed), equal K")
        summary = ev.get("summary", {})
        order = in_taxonomy_order(ev, summary)
        header = ["sub-motion", "K general", f"general error at its K ({units})"]
        with_mm = unit != units  # the plot is in mm: give the table's errors in mm beside the unit K was chosen in
        if with_mm:
            header.append("general error at its K (mm)")
        header += ["K own space for the same error", "K own space selected"]
        rows = []
        for m in order:
            sm = summary[m]
            row = [m, sm.get("k_general"), sm.get("general_error_at_k_general")]
            if with_mm:
                row.append(float(np.interp(sm["k_general"], ks, np.asarray(cmp[m]["general_mm"], dtype=float)))
                           if m in cmp and cmp[m].get("general_mm") else float("nan"))
            rows.append(row + [sm.get("k_bin_for_same_error") if sm.get("k_bin_for_same_error") is not None else "none",
                               sm.get("k_bin_selected")])
        page.table(header, rows)
        page.paragraph("K: number of principal components. 'K own space for the same error': the fewest components "
                       "of the sub-motion's own space that reconstruct its held-out frames as well as the general "
                       "space does with its K ('none': no K on the grid does).", cls="muted")
    else:
        why = ev.get("skipped") or ("this prior carries no held-out evaluation (imported SMES spaces have none; "
                                    "'sportscap priors build' makes one when the fits come from two or more athletes)")
        page.paragraph(f"No held-out plot: {why}.", cls="warn")

    counts = _frame_counts(space)
    if counts:
        page.heading("Frames per sub-motion and athlete")
        p = figures.grouped_bars(counts, out / "frame_counts.png", "frames per sub-motion", "frames")
        images.append(p)
        page.image(p.name)
        athletes = sorted({a for per in counts.values() for a in per})
        page.table(["space", *[f"{a} (frames)" for a in athletes]],
                   [[m, *[per.get(a, 0) for a in athletes]] for m, per in counts.items()])

    html = page.write(out / "index.html")
    return PriorReport(html=html, images=tuple(images))
