"""Springboard dives from 3 m: take-off, somersaults in tuck or pike, twist, head-first entry.

Heading frame: the diver faces +Z on the board end (floor_y = 3.0 m), the water surface is y = 0.
Pitch is the somersault angle (+ forward); every dive ends at pitch = 180 (mod 360): head first, arms
overhead, hands first into the water.
"""
from __future__ import annotations

from simulate.motions import Key, Move, Segment

BOARD = 3.0
_PELVIS = 0.93 + BOARD  # standing pelvis height on the board

# Poses (channels) reused by several dives.
STAND = dict(hip_flex=0, knee=0, ankle=0, spine_flex=0, neck_flex=0, arm_elev=8, arm_fwd=0, elbow=5, arm_twist=0)
# Arm angles are in the torso frame: with the hips folded the legs lie along the torso, so hands reaching
# for the shins point "up" the torso (elevation > 90).
TUCK = dict(hip_flex=128, knee=138, ankle=40, spine_flex=38, neck_flex=18, arm_elev=100, arm_fwd=80, elbow=60,
            arm_twist=0, hip_abd=4)
PIKE = dict(hip_flex=145, knee=0, ankle=45, spine_flex=30, neck_flex=12, arm_elev=150, arm_fwd=88, elbow=5,
            arm_twist=0, hip_abd=0)
STRAIGHT_ARMS_IN = dict(hip_flex=0, knee=0, ankle=40, spine_flex=0, neck_flex=0, arm_elev=10, arm_fwd=70,
                        elbow=110, arm_twist=-20, hip_abd=0)
LINE = dict(hip_flex=0, knee=0, ankle=45, spine_flex=-4, neck_flex=-5, arm_elev=178, arm_fwd=90, elbow=0,
            arm_twist=0, hip_abd=0)


def _take_off(back: bool) -> Segment:
    lean = -18 if back else 18          # lean into the rotation at the last contact
    return Segment("take-off", 0.95, (
        Key.at(0.0, **STAND, pitch=0, twist=0, px=0, py=_PELVIS, pz=0),
        Key.at(0.3, hip_flex=0, knee=0, ankle=22, arm_elev=165, arm_fwd=70, elbow=10, py=_PELVIS + 0.04),
        Key.at(0.6, hip_flex=62, knee=85, ankle=-22, spine_flex=28 if not back else 10, arm_elev=35, arm_fwd=-60,
               elbow=15, pitch=lean * 0.4, py=_PELVIS - 0.3),
        Key.at(0.95, hip_flex=0, knee=0, ankle=35, spine_flex=0, arm_elev=165, arm_fwd=90, elbow=5,
               pitch=lean, py=_PELVIS + 0.1, pz=0.05 if not back else -0.05),
    ), contact=True, floor_y=BOARD)


def _entry(pitch: float, pz: float, twist: float = 0.0) -> Segment:
    s = 1 if pitch > 0 else -1
    return Segment("entry", 0.3, (         # hands first through the surface until the hips reach it
        Key.at(0.0, py=1.35, pz=pz, px=0),
        Key.at(0.12, **LINE, pitch=pitch - s * 6, twist=twist),
        Key.at(0.3, **LINE, pitch=pitch + s * 3, twist=twist),
    ), contact=False)


def _somersaults(variant: str, shape: dict, turns: float, back: bool, duration: float) -> Segment:
    """Take-off lean to kick-out: most of the rotation happens in the closed shape."""
    s = -1 if back else 1
    total = 360 * turns - 24           # degrees from the take-off lean (18) to the entry key (6 short of vertical)
    return Segment("somersault", duration, (
        Key.at(0.0, pitch=s * 18 + s * 8),
        Key.at(0.22, **shape, pitch=s * (18 + 0.14 * total)),
        Key.at(duration - 0.2, **shape, pitch=s * (18 + 0.80 * total)),
        Key.at(duration, hip_flex=35, knee=30 if shape is TUCK else 0, spine_flex=10, neck_flex=0, arm_elev=150,
               arm_fwd=90, elbow=20, arm_twist=0, pitch=s * (18 + 0.92 * total)),
    ), contact=False, airborne=True, variant=variant)


def forward_tuck(turns: float = 1.5) -> Move:
    """Forward somersaults in tuck (103C: 1.5, 105C: 2.5)."""
    code = {1.5: "103C", 2.5: "105C"}.get(turns, "1xxC")
    return Move(f"{code} forward {turns:g} somersaults tuck", "diving",
                (_take_off(False), _somersaults("tuck", TUCK, turns, False, 1.2),
                 _entry(360 * turns, 1.3)))


def forward_pike(turns: float = 2.5) -> Move:
    code = {1.5: "103B", 2.5: "105B"}.get(turns, "1xxB")
    return Move(f"{code} forward {turns:g} somersaults pike", "diving",
                (_take_off(False), _somersaults("pike", PIKE, turns, False, 1.2),
                 _entry(360 * turns, 1.3)))


def back_tuck(turns: float = 1.5) -> Move:
    """Back somersaults in tuck (203C): rotates backwards, moves away from the board behind the diver."""
    return Move(f"203C back {turns:g} somersaults tuck", "diving",
                (_take_off(True), _somersaults("tuck", TUCK, turns, True, 1.2),
                 _entry(-360 * turns, -1.2)))


def forward_twist() -> Move:
    """5132D: forward 1.5 somersaults with one twist (pike opening, straight twisting, entry)."""
    return Move("5132D forward 1.5 somersaults 1 twist", "diving", (
        _take_off(False),
        Segment("somersault", 0.35, (
            Key.at(0.0, pitch=26, twist=0),
            Key.at(0.2, **PIKE, pitch=110),
            Key.at(0.35, hip_flex=40, knee=0, spine_flex=10, arm_elev=120, arm_fwd=80, elbow=40, pitch=175),
        ), contact=False, airborne=True, variant="pike"),
        Segment("twist", 0.85, (
            Key.at(0.15, **STRAIGHT_ARMS_IN, pitch=250, twist=60),
            Key.at(0.6, **STRAIGHT_ARMS_IN, pitch=400, twist=330),
            Key.at(0.85, hip_flex=10, arm_elev=150, arm_fwd=90, elbow=20, arm_twist=0, pitch=470, twist=360),
        ), contact=False, airborne=True, variant="straight"),
        _entry(540, 1.3, twist=360),
    ))


def dives() -> tuple[Move, ...]:
    """The dives a simulated diving session cycles through."""
    return (forward_tuck(1.5), forward_pike(2.5), back_tuck(1.5), forward_twist(), forward_tuck(2.5))
