"""Simulated athletes: body shape (betas with a realistic height spread), tempo, amplitude and movement style.

Everything is drawn from one seeded generator, so a session is reproducible from its seed. The per-athlete
differences are what a per-sub-motion PCA has to find: amplitude gains and style offsets per channel, and each
trial adds key jitter and smooth style noise on top. All of them are coherent, as real athletes' are: most of
the variation moves an anatomical synergy as a whole (`motions.SYNERGIES`, both sides together), only a share
`STYLE_INDEPENDENT` of the std is per channel (and per side); the per-channel std is the documented amplitude.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from simulate.motions import Variation, coherent_normal
from simulate.poses import JOINT_CHANNELS

__all__ = ["Athlete", "sample_athletes", "HEIGHTS", "trial_variation", "STYLE_INDEPENDENT"]

# Share of the std of every style term that is independent per channel; the rest (91 % of the variance) is
# shared within the channel's synergy. Real trial-to-trial and athlete-to-athlete variation is this kind of
# low-dimensional, coordinated change, not independent noise on every joint.
STYLE_INDEPENDENT = 0.3

# (mean, std) standing height in metres per sport (elite athletes are smaller in diving and gymnastics).
HEIGHTS: dict[str, tuple[float, float]] = {"diving": (1.68, 0.07), "boxing": (1.76, 0.07),
                                            "gymnastics": (1.62, 0.07)}


@dataclass(frozen=True, eq=False)
class Athlete:
    """One simulated athlete.

    betas:      (S,) float64 shape coefficients of the body model.
    height_m:   standing height of the shaped model at zero pose, metres.
    tempo:      > 1 is slower (durations multiply by it).
    gains:      joint channel -> amplitude factor; bias_deg: joint channel -> constant offset (degrees).
    """

    athlete_id: str
    sex: str
    betas: np.ndarray
    height_m: float
    tempo: float
    gains: dict[str, float]
    bias_deg: dict[str, float]
    noise_deg: float


def _fit_height(betas: np.ndarray, target: float, height_fn: Callable[[np.ndarray], float],
                free: int) -> tuple[np.ndarray, float]:
    """Move betas along the height gradient of the first `free` coefficients until the height hits `target`."""
    h0 = height_fn(betas)
    grad = np.zeros_like(betas)
    for i in range(min(free, betas.size)):
        e = np.zeros_like(betas)
        e[i] = 0.5
        grad[i] = (height_fn(betas + e) - h0) / 0.5
    g2 = float(grad @ grad)
    if g2 < 1e-12:  # a model without height directions: keep the shape as drawn
        return betas, h0
    b = betas.copy()
    h = h0
    for _ in range(4):  # height is nearly linear in betas: a few Newton steps along the gradient
        b = b + grad * (target - h) / g2
        h = height_fn(b)
        if abs(h - target) < 5e-4:
            break
    return b, h


def sample_athletes(n: int, sport: str, num_betas: int, height_fn: Callable[[np.ndarray], float],
                    rng: np.random.Generator, shape_std: float = 0.8,
                    heights: Sequence[float] | None = None) -> tuple[Athlete, ...]:
    """Draw `n` athletes: betas ~ N(0, shape_std) on up to 10 coefficients, then set to a sampled height
    (or to `heights[i]` metres when given: e.g. three clearly different people)."""
    mean, std = HEIGHTS.get(sport, (1.72, 0.08))
    out = []
    for i in range(n):
        sex = "female" if rng.random() < 0.5 else "male"
        betas = np.zeros(num_betas)
        k = min(10, num_betas)
        betas[:k] = rng.normal(0.0, shape_std, size=k)
        target = float(np.clip(rng.normal(mean + (0.05 if sex == "male" else -0.05), std),
                               mean - 2.5 * std, mean + 2.5 * std))
        if heights is not None:
            target = float(heights[i])
        betas, height = _fit_height(betas, target, height_fn, free=k)
        g = np.clip(1.0 + coherent_normal(rng, 0.08, STYLE_INDEPENDENT), 0.8, 1.2)
        gains = {c: float(v) for c, v in zip(JOINT_CHANNELS, g)}
        bias = {c: float(v) for c, v in zip(JOINT_CHANNELS, coherent_normal(rng, 3.0, STYLE_INDEPENDENT))}
        out.append(Athlete(f"Athlete{i + 1:02d}", sex, betas, float(height),
                           float(np.clip(rng.normal(1.0, 0.06), 0.88, 1.12)), gains, bias,
                           float(rng.uniform(2.0, 4.0))))
    return tuple(out)


def trial_variation(athlete: Athlete, num_segments: int, rng: np.random.Generator,
                    still: bool = False) -> Variation:
    """The athlete's style plus this trial's own jitter (tempo per segment, keys, smooth noise).

    `still` (static trials): no amplitude or key changes, only a small sway.
    """
    if still:
        return Variation(tempo=1.0, bias_deg={c: 0.3 * v for c, v in athlete.bias_deg.items()}, noise_deg=0.6)
    return Variation(tempo=athlete.tempo, segment_jitter=tuple(rng.normal(1.0, 0.04, size=num_segments).clip(0.9, 1.1)),
                     gains=athlete.gains, bias_deg=athlete.bias_deg, key_jitter_deg=2.5, noise_deg=athlete.noise_deg,
                     independent=STYLE_INDEPENDENT)
