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


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write `fig` to `path` (PNG) atomically and close it."""
    plt = _plt()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight")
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
) -> Path:
    """Per-marker residual over time. residual_mm: (T, M), NaN = gap (grey); outlier: (T, M) bool (red crosses)."""
    plt = _plt()
    T, M = residual_mm.shape
    fig, ax = plt.subplots(figsize=(11, max(3.0, 0.16 * M + 1.2)))
    cmap = plt.get_cmap("viridis").with_extremes(bad="#cccccc")
    data = np.ma.masked_invalid(residual_mm.T)
    im = ax.imshow(data, aspect="auto", interpolation="nearest", cmap=cmap, vmin=0, vmax=vmax_mm,
                   extent=(0, T / rate_hz, M - 0.5, -0.5))
    if outlier is not None and outlier.any():
        t_idx, m_idx = np.nonzero(outlier)
        ax.scatter(t_idx / rate_hz, m_idx, marker="x", s=14, c="red", linewidths=0.8, label="flagged outlier")
        ax.legend(loc="upper right", fontsize=7)
    ax.set_yticks(range(M))
    ax.set_yticklabels(labels, fontsize=6)
    ax.set_xlabel("time (s)")
    ax.set_title(title or "marker residual (mm); grey = gap")
    fig.colorbar(im, ax=ax, label="mm", fraction=0.03, pad=0.01)
    return save_figure(fig, path)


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


def contact_sheet(images: Sequence[np.ndarray], captions: Sequence[str], cols: int, path: str | Path,
                  title: str = "") -> Path:
    """Tile equally sized (H, W, 3) uint8 images in a grid with a caption under each."""
    plt = _plt()
    rows = int(np.ceil(len(images) / cols))
    h, w = images[0].shape[:2]
    fig, axes = plt.subplots(rows, cols, figsize=(cols * w / 100, rows * (h / 100 + 0.3)), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, img, cap in zip(axes.ravel(), images, captions):
        ax.imshow(img)
        ax.set_title(cap, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)
