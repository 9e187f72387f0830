"""Boxing / kickboxing rounds: guard, punches (jab, cross), a front kick and dodges (slip, duck).

Orthodox stance: left foot forward, the body turned about 30 degrees to its right (root twist -30) so the
left shoulder leads. Every action starts and ends in GUARD, so actions chain in any order without pops.
"""
from __future__ import annotations

import numpy as np

from simulate.motions import Key, Move, Segment

GUARD = dict(hip_flex_l=22, hip_flex_r=-12, hip_abd=7, knee_l=28, knee_r=22, ankle_l=-8, ankle_r=10,
             spine_flex=10, spine_twist=0, spine_bend=0, neck_flex=8,
             arm_elev=55, arm_fwd=100, arm_twist=-40, elbow=125, twist=-30, py=0.88)  # fists before the chin


def guard(duration: float = 0.8) -> Segment:
    """Bouncing on the balls of the feet, hands up."""
    n = max(2, int(round(duration / 0.2)))
    keys = [Key.at(duration * i / n, **{**GUARD, "knee_l": GUARD["knee_l"] + (8 if i % 2 else 0),
                                        "knee_r": GUARD["knee_r"] + (8 if i % 2 else 0)}) for i in range(n + 1)]
    return Segment("guard", duration, tuple(keys))


def jab() -> Segment:
    return Segment("punch", 0.42, (
        Key.at(0.0, **GUARD),
        Key.at(0.16, arm_elev_l=86, arm_fwd_l=95, arm_twist_l=-85, elbow_l=4, spine_twist=-12, twist=-34,
               neck_flex=12),
        Key.at(0.42, **GUARD),
    ))


def cross() -> Segment:
    return Segment("punch", 0.5, (
        Key.at(0.0, **GUARD),
        Key.at(0.2, arm_elev_r=86, arm_fwd_r=112, arm_twist_r=-85, elbow_r=4, spine_twist=28, twist=-14,
               ankle_r=25, knee_r=14, hip_rot_r=20),
        Key.at(0.5, **GUARD),
    ))


def front_kick() -> Segment:
    """Rear-leg push kick: chamber, extend at hip height, re-chamber, back to guard."""
    return Segment("kick", 0.85, (
        Key.at(0.0, **GUARD),
        Key.at(0.22, hip_flex_r=95, knee_r=105, ankle_r=0, spine_flex=-5, knee_l=18, twist=-20),
        Key.at(0.42, hip_flex_r=88, knee_r=8, ankle_r=-15, spine_flex=-14, knee_l=12),
        Key.at(0.62, hip_flex_r=90, knee_r=100, spine_flex=-4),
        Key.at(0.85, **GUARD),
    ))


def slip(side: float) -> Segment:
    """Slip a punch: lean the head off the centre line (side +1 = to the left), knees bend."""
    return Segment("dodge", 0.55, (
        Key.at(0.0, **GUARD),
        Key.at(0.22, spine_bend=22 * side, spine_twist=-10 * side, spine_flex=18, knee=48, hip_flex_l=45,
               hip_flex_r=18, py=0.8),
        Key.at(0.55, **GUARD),
    ))


def duck() -> Segment:
    return Segment("dodge", 0.6, (
        Key.at(0.0, **GUARD),
        Key.at(0.25, spine_flex=35, neck_flex=-10, knee=75, hip_flex_l=75, hip_flex_r=50, py=0.7),
        Key.at(0.6, **GUARD),
    ))


def round_(rng: np.random.Generator, actions: int = 6) -> Move:
    """A round: guard, then `actions` random actions, each followed by a little guard; every kind at least once."""
    kinds = [jab, cross, front_kick, lambda: slip(1.0), lambda: slip(-1.0), duck]
    order = [0, 2, 3 + int(rng.integers(0, 3))]                # a punch, the kick, a dodge: all sub-motions
    order += list(rng.integers(0, len(kinds), size=max(0, actions - len(order))))
    rng.shuffle(order)
    segs = [guard(0.8)]
    for k in order:
        segs.append(kinds[int(k)]())
        segs.append(guard(float(rng.uniform(0.4, 0.8))))
    return Move("boxing round", "boxing", tuple(segs))
