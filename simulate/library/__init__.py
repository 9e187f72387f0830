"""The motion library: keyframed moves per sport, their sub-motion vocabulary and the static calibration pose."""
from __future__ import annotations

import numpy as np

from core.errors import UserInputError
from simulate.library import boxing, diving, gymnastics
from simulate.motions import Key, Move, Segment

__all__ = ["SPORTS", "SUBMOTIONS", "trial_move", "static_move", "check_sport"]

SPORTS: tuple[str, ...] = ("diving", "boxing", "gymnastics")
SUBMOTIONS: dict[str, tuple[str, ...]] = {
    "diving": ("take-off", "somersault", "twist", "entry"),   # somersault variants: tuck, pike
    "boxing": ("guard", "punch", "kick", "dodge"),
    "gymnastics": ("run", "handspring", "flight", "landing"),
}


def check_sport(sport: str) -> str:
    if sport not in SPORTS:
        raise UserInputError(f"unknown sport {sport!r}", hint=f"use one of {', '.join(SPORTS)}")
    return sport


def trial_move(sport: str, trial_index: int, rng: np.random.Generator) -> Move:
    """The move of trial `trial_index` (0-based) of an athlete: dives cycle through the dive list so every
    sub-motion appears within four trials; boxing rounds are random combinations; gymnastics varies the run-up."""
    check_sport(sport)
    if sport == "diving":
        dives = diving.dives()
        return dives[trial_index % len(dives)]
    if sport == "boxing":
        return boxing.round_(rng, actions=int(rng.integers(5, 8)))
    return gymnastics.front_handspring(steps=int(rng.integers(3, 6)))


def static_move(duration: float = 3.0, pose: str = "A") -> Move:
    """Standing calibration trial: A-pose (arms 45 degrees down) or T-pose, feet hip-width, still."""
    arms = dict(arm_elev=90, arm_fwd=0) if pose == "T" else dict(arm_elev=45, arm_fwd=5)
    keys = (Key.at(0.0, **arms, hip_abd=4, elbow=5, px=0, py=0.93, pz=0),
            Key.at(duration, **arms, hip_abd=4, elbow=5))
    return Move(f"static {pose}-pose", "static", (Segment("static", duration, keys),))
