"""Matplotlib (Agg) figures for reports, written atomically as PNG."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from core.atomic import atomic_path


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110, tight: bool = True) -> Path:
    """Write `fig` to `path` (PNG) atomically and close it. tight=False keeps the figure's own margins (the
    tight bounding box measures every text again: half the time of a heatmap with 40 marker labels)."""
    plt = _plt()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight" if tight else None)
    plt.close(fig)
    return Path(path)


def residual_heatmap(
    residual_mm: np.ndarray,
    labels: Sequence[str],
    rate_hz: float,
    path: str | Path,
    outlier: np.ndarray | None = None,
    vmax_mm: float = 30.0,
    title: str = "",
    events: Sequence[tuple[int, str]] = (),
    frame_valid: np.ndarray | None = None,
) -> Path:
    """Per-marker residual over time. residual_mm: (T, M), NaN = gap (light grey); outlier: (T, M) bool (red
    crosses); events: (frame, label) drawn as dashed lines; frame_valid: (T,) frames without a fit are dark grey.
    Time in seconds below, frame numbers above."""
    plt = _plt()
    T, M = residual_mm.shape
    height = max(3.0, 0.16 * M + 1.2)
    fig, ax = plt.subplots(figsize=(11, height))
    # fixed margins in inches (labels left, frame axis and title above, time axis below)
    fig.subplots_adjust(left=0.6 / 11, right=1 - 1.1 / 11, bottom=0.5 / height, top=1 - 0.75 / height)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#cccccc")
    data = np.ma.masked_invalid(residual_mm.T)
    im = ax.imshow(data, aspect="auto", interpolation="nearest", cmap=cmap, vmin=0, vmax=vmax_mm,
                   extent=(0, T / rate_hz, M - 0.5, -0.5))
    if frame_valid is not None and not np.all(frame_valid):
        unfit = np.ma.masked_where(np.broadcast_to(np.asarray(frame_valid, bool)[None, :], (M, T)), np.ones((M, T)))
        ax.imshow(unfit, aspect="auto", interpolation="nearest", cmap=plt.get_cmap("Greys"), vmin=0, vmax=2,
                  extent=(0, T / rate_hz, M - 0.5, -0.5))
    if outlier is not None and outlier.any():
        t_idx, m_idx = np.nonzero(outlier)
        ax.scatter(t_idx / rate_hz, m_idx, marker="x", s=14, c="red", linewidths=0.8)
    for frame, label in events:
        ax.axvline(frame / rate_hz, color="white", linewidth=0.8, linestyle="--")
        ax.text(frame / rate_hz, -0.3, label, fontsize=6, rotation=90, va="top", ha="right", color="white")
    ax.set_yticks(range(M))
    ax.set_yticklabels(labels, fontsize=6)
    ax.set_xlabel("time (s)")
    top = ax.secondary_xaxis("top", functions=(lambda s: s * rate_hz, lambda f: f / rate_hz))
    top.set_xlabel("frame", fontsize=8)
    top.tick_params(labelsize=7)
    ax.set_title(title or "marker residual (mm); grey = gap", fontsize=10)
    fig.colorbar(im, ax=ax, label=f"residual (mm, colour scale capped at {vmax_mm:.0f})", fraction=0.03, pad=0.01)
    return save_figure(fig, path, dpi=100, tight=False)


def curves(
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    path: str | Path,
    xlabel: str,
    ylabel: str,
    title: str,
    hline: float | None = None,
    xmax: float | None = None,
    styles: Mapping[str, Mapping] | None = None,
) -> Path:
    """Several named (x, y) curves on one axis (explained variance vs K, error vs K); x cut at `xmax`.
    styles: per series name, matplotlib line keywords (color, linestyle, ...) that replace the defaults."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for name, (x, y) in series.items():
        kw = {"linewidth": 2.2 if name == "general" else 1.4, "linestyle": "--" if name == "general" else "-"}
        kw.update((styles or {}).get(name, {}))
        ax.plot(x, y, marker=".", label=name, **kw)
    if hline is not None:
        ax.axhline(hline, color="grey", linewidth=0.8, linestyle=":")
    if xmax is not None:
        ax.set_xlim(0, xmax)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def grouped_bars(counts: Mapping[str, Mapping[str, int]], path: str | Path, title: str, ylabel: str) -> Path:
    """counts[group][series] -> bar height (frames per sub-motion and athlete)."""
    plt = _plt()
    groups = list(counts)
    series = sorted({s for g in counts.values() for s in g})
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for i, s in enumerate(series):
        ax.bar(x + i * width, [counts[g].get(s, 0) for g in groups], width, label=s)
    ax.set_xticks(x + width * (len(series) - 1) / 2)
    ax.set_xticklabels(groups, rotation=20)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def _wrap(caption: str, font, width: int) -> list[tuple[str, bool]]:
    """Caption lines (split on newline, then wrapped at spaces to `width` px), each with whether it is the
    caption's first line (drawn dark; the reasons under it are drawn in orange)."""
    out = []
    for i, para in enumerate(caption.split("\n")):
        cur = ""
        for word in para.split(" "):
            if cur and font.getlength(f"{cur} {word}") > width:
                out.append((cur, i == 0))
                cur = "  " + word if i > 0 else word  # continued reason lines indent
            else:
                cur = f"{cur} {word}" if cur else word
        out.append((cur, i == 0))
    return out


def contact_sheet(images: Sequence[np.ndarray], captions: Sequence[str], cols: int, path: str | Path,
                  title: str = "", row_labels: Sequence[str] = (), legend: Sequence[tuple[str, str]] = ()) -> Path:
    """Tile equally sized (H, W, 3) uint8 images in a grid, a caption (lines split on newline) under each.

    Composed with Pillow, not matplotlib: a sheet of 12 renders took ~1 s in matplotlib's layout engine.
    row_labels: text at the left of each row; legend: (text, colour) pairs after the title.
    """
    from PIL import Image, ImageDraw, ImageFont

    rows = int(np.ceil(len(images) / cols))
    h, w = images[0].shape[:2]
    font = ImageFont.load_default(size=12)
    big = ImageFont.load_default(size=14)
    line = 15
    captions = [_wrap(c, font, w - 6) for c in captions]
    cap_lines = max((len(c) for c in captions), default=1)
    cap_h = cap_lines * line + 6
    left = 8 + max((int(font.getlength(r)) for r in row_labels), default=0) + (8 if row_labels else 0)
    width = left + cols * w + 6
    # title and legend items flow left to right, onto more lines when the sheet is narrow
    heads = ([(title, "#222222")] if title else []) + list(legend)
    placed, x, y = [], 8, 8
    for text, colour in heads:
        tw = int(big.getlength(text))
        if x > 8 and x + tw > width - 4:
            x, y = 8, y + 18
        placed.append((x, y, text, colour))
        x += tw + 16
    top = (y + 22) if heads else 6
    sheet = Image.new("RGB", (width, top + rows * (h + cap_h)), "white")
    draw = ImageDraw.Draw(sheet)
    for x, y, text, colour in placed:
        draw.text((x, y), text, fill=colour, font=big)
    for i, (img, cap) in enumerate(zip(images, captions)):
        r, c = divmod(i, cols)
        x0, y0 = left + c * w, top + r * (h + cap_h)
        sheet.paste(Image.fromarray(np.ascontiguousarray(img[..., :3])), (x0, y0))
        for k, (text, first) in enumerate(cap):
            draw.text((x0 + 4, y0 + h + 2 + k * line), text, fill="#222222" if first else "#a04000", font=font)
    for r, label in enumerate(row_labels[:rows]):
        draw.text((8, top + r * (h + cap_h) + h // 2 - 6), label, fill="#222222", font=font)
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="png")
    return Path(path)
