"""Capture faults as pure numpy functions: noise, occlusion gaps, label swaps and ghost points.

Every function takes a seeded `np.random.Generator` and never mutates its inputs. Arrays follow the
project's conventions: markers (T, K, 3) float64 metres, Y up; masks (T, K) bool, True = missing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import UserInputError

__all__ = ["FaultConfig", "Swap", "add_noise", "add_dropouts", "inject_swaps", "make_ghosts", "neighbour_pairs"]


@dataclass(frozen=True)
class FaultConfig:
    """What the virtual Vicon gets wrong. `FaultConfig.clean()` turns every fault off.

    noise_mm:      per-axis standard deviation of the marker noise, mm.
    occlusion:     physical occlusion from the virtual cameras (body in the way, folded limbs, water).
    gap_rate:      target share of missing marker samples (occlusion included); random whole-marker dropouts
                   top the physical occlusion up to it, preferring markers that are nearly occluded anyway.
    gap_median_frames: median dropout length (lognormal, clipped to 2..T/3).
    swap_rate:     share of frames inside an injected label swap between two neighbouring markers.
    swap_frames:   (min, max) length of one swap, frames.
    ghost_rate:    mean number of ghost (unlabeled) points per frame; ghost_frames: (min, max) track length.
    """

    noise_mm: float = 1.5
    occlusion: bool = True
    gap_rate: float = 0.08
    gap_median_frames: float = 12.0
    swap_rate: float = 0.01
    swap_frames: tuple[int, int] = (2, 6)
    ghost_rate: float = 0.5
    ghost_frames: tuple[int, int] = (5, 60)

    @staticmethod
    def clean() -> "FaultConfig":
        return FaultConfig(noise_mm=0.0, occlusion=False, gap_rate=0.0, swap_rate=0.0, ghost_rate=0.0)

    @property
    def any(self) -> bool:
        return bool(self.noise_mm or self.occlusion or self.gap_rate or self.swap_rate or self.ghost_rate)

    def validate(self) -> "FaultConfig":
        checks = [(0 <= self.noise_mm <= 50, f"noise_mm must be in 0..50, got {self.noise_mm}"),
                  (0 <= self.gap_rate < 0.9, f"gap_rate must be in 0..0.9, got {self.gap_rate}"),
                  (0 <= self.swap_rate <= 0.2, f"swap_rate must be in 0..0.2, got {self.swap_rate}"),
                  (0 <= self.ghost_rate <= 20, f"ghost_rate must be in 0..20, got {self.ghost_rate}"),
                  (1 <= self.swap_frames[0] <= self.swap_frames[1], f"swap_frames must be (min, max), got {self.swap_frames}"),
                  (1 <= self.ghost_frames[0] <= self.ghost_frames[1], f"ghost_frames must be (min, max), got {self.ghost_frames}"),
                  (self.gap_median_frames >= 1, f"gap_median_frames must be >= 1, got {self.gap_median_frames}")]
        for ok, msg in checks:
            if not ok:
                raise UserInputError(msg)
        return self


@dataclass(frozen=True)
class Swap:
    """Labels `a` and `b` exchanged in frames start..stop-1 (stop exclusive): the file's column `a` holds
    marker b's trajectory there and vice versa."""

    start: int
    stop: int
    a: str
    b: str


def add_noise(markers: np.ndarray, std_m: float, rng: np.random.Generator) -> np.ndarray:
    """Markers plus isotropic Gaussian noise of `std_m` metres per axis (NaN stays NaN)."""
    if std_m <= 0:
        return markers.copy()
    return markers + rng.normal(0.0, std_m, size=markers.shape)


def add_dropouts(missing: np.ndarray, target_rate: float, median_frames: float, rng: np.random.Generator,
                 weights: np.ndarray | None = None) -> np.ndarray:
    """Add whole-marker dropouts (contiguous runs of missing frames) until `target_rate` of samples are missing.

    missing: (T, K) bool, already missing samples (physical occlusion); weights: (T, K) >= 0, where dropouts
    prefer to start (e.g. markers seen by few cameras); uniform when None. Returns a new mask.
    """
    out = missing.copy()
    T, K = out.shape
    if target_rate <= 0 or T == 0 or K == 0:
        return out
    w = np.ones((T, K)) if weights is None else np.asarray(weights, float) + 1e-3
    p = (w / w.sum()).ravel()
    need = int(round(target_rate * T * K)) - int(out.sum())
    for _ in range(10_000):  # bounded: each round adds at least one sample unless the mask is full
        if need <= 0:
            break
        n = max(1, int(0.5 * need / (1.38 * median_frames)))   # half the gap at a time: no big overshoot
        starts = rng.choice(T * K, size=n, p=p)
        lengths = np.clip(np.round(rng.lognormal(np.log(median_frames), 0.8, size=n)), 2, max(2, T // 3)).astype(int)
        t0, k = np.divmod(starts, K)
        for a, kk, L in zip(t0, k, lengths):          # a loop over gaps (few), not frames
            out[a:a + L, kk] = True
        need = int(round(target_rate * T * K)) - int(out.sum())
    return out


def neighbour_pairs(rest_markers: np.ndarray, max_dist_m: float = 0.15, min_dist_m: float = 0.03) -> np.ndarray:
    """(P, 2) int index pairs of markers `min_dist_m`..`max_dist_m` apart at rest (label-swap candidates:
    neighbours get confused; markers closer than a ball's width apart are one blob, not a swap)."""
    d = np.linalg.norm(rest_markers[:, None] - rest_markers[None], axis=-1)
    i, j = np.nonzero(np.triu((d < max_dist_m) & (d >= min_dist_m), k=1))
    return np.stack([i, j], axis=1)


def inject_swaps(markers: np.ndarray, missing: np.ndarray, labels: tuple[str, ...], pairs: np.ndarray,
                 rate: float, frames: tuple[int, int], rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray, tuple[Swap, ...]]:
    """Exchange the columns of neighbouring marker pairs over short frame ranges.

    About `rate * T` frames end up inside a swap; swaps never overlap in time and both markers are present
    for the whole range (a swap the file cannot show is not a swap). Returns new markers, mask and the swaps.
    """
    T = markers.shape[0]
    out, miss = markers.copy(), missing.copy()
    swaps: list[Swap] = []
    if rate <= 0 or len(pairs) == 0 or T < frames[0]:
        return out, miss, ()
    busy = np.zeros(T, bool)
    budget = int(round(rate * T))
    used = 0
    for _ in range(50 * max(1, budget)):
        if used >= budget:
            break
        L = int(rng.integers(frames[0], frames[1] + 1))
        if T - L < 1:
            break
        a = int(rng.integers(0, T - L + 1))
        i, j = pairs[int(rng.integers(0, len(pairs)))]
        if busy[max(0, a - 1):a + L + 1].any() or miss[a:a + L, [i, j]].any():
            continue
        out[a:a + L, [i, j]] = out[a:a + L, [j, i]]
        busy[a:a + L] = True
        used += L
        swaps.append(Swap(a, a + L, labels[i], labels[j]))
    swaps.sort(key=lambda s: s.start)
    return out, miss, tuple(swaps)


def make_ghosts(markers: np.ndarray, rate: float, frames: tuple[int, int], rng: np.random.Generator,
                floor_y: float = 0.0) -> np.ndarray:
    """Ghost points (G tracks, NaN outside their lifetime): (T, G, 3) metres.

    Half are reflections fixed in the lab (somewhere in the capture volume near the floor), half are
    duplicates riding 2-6 cm beside a real marker (a split reconstruction), both with jitter.
    """
    T, K = markers.shape[:2]
    if rate <= 0 or T == 0:
        return np.full((T, 0, 3), np.nan)
    mean_len = 0.5 * (frames[0] + frames[1])
    G = max(1, int(round(rate * T / mean_len)))
    ghosts = np.full((T, G, 3), np.nan)
    finite = np.isfinite(markers).all(-1)
    centre = np.nanmean(markers.reshape(-1, 3), axis=0)
    for g in range(G):                                # a loop over ghost tracks (few)
        L = int(rng.integers(frames[0], frames[1] + 1))
        a = int(rng.integers(0, max(1, T - L + 1)))
        b = min(T, a + L)
        if g % 2 == 0 or not finite.any():
            p = centre + rng.uniform(-2.0, 2.0, size=3)
            p[1] = floor_y + rng.uniform(0.0, 0.4)
            ghosts[a:b, g] = p + rng.normal(0.0, 0.001, size=(b - a, 3))
        else:
            k = int(rng.integers(0, K))
            d = rng.normal(size=3)
            d *= rng.uniform(0.02, 0.06) / np.linalg.norm(d)
            ghosts[a:b, g] = markers[a:b, k] + d + rng.normal(0.0, 0.001, size=(b - a, 3))
    return ghosts
