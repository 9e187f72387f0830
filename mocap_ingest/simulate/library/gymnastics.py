"""Floor tumbling: a short run, a front handspring (hands on the floor, body inverted), flight, landing.

Heading frame: the gymnast runs along +Z on the floor (y = 0). Pitch is the forward rotation: 0 upright,
~180 in the handstand, 360 upright again on landing.
"""
from __future__ import annotations

from mocap_ingest.simulate.motions import Key, Move, Segment


def run(steps: int = 4, step_time: float = 0.3, speed: float = 4.5) -> Segment:
    """Running steps; the body leans forward, arms swing opposite to the legs."""
    keys = [Key.at(0.0, hip_flex=0, knee=10, arm_elev=20, elbow=95, arm_twist=-85, spine_flex=8, pitch=4,
                   px=0, py=0.93, pz=0)]
    for i in range(1, steps + 1):
        lead, trail = ("l", "r") if i % 2 else ("r", "l")
        t = i * step_time
        keys.append(Key.at(t - 0.5 * step_time, **{
            f"hip_flex_{lead}": 55, f"knee_{lead}": 60, f"hip_flex_{trail}": -18, f"knee_{trail}": 95,
            f"ankle_{trail}": 30, f"arm_fwd_{lead}": -60, f"arm_fwd_{trail}": 75, f"arm_elev_{lead}": 35,
            f"arm_elev_{trail}": 45}, pitch=8))
        keys.append(Key.at(t, **{f"hip_flex_{lead}": 30, f"knee_{lead}": 20, f"hip_flex_{trail}": 5,
                                 f"knee_{trail}": 60, f"ankle_{trail}": 10, f"arm_fwd_{lead}": -20,
                                 f"arm_fwd_{trail}": 30, f"arm_elev_{lead}": 25, f"arm_elev_{trail}": 25},
                          pz=speed * t))
    return Segment("run", steps * step_time, tuple(keys))


def handspring(z0: float) -> Segment:
    """Hurdle, reach down, hands on the floor, kick over to the inverted position."""
    return Segment("handspring", 0.7, (
        Key.at(0.0, hip_flex_l=20, hip_flex_r=0, knee=20, arm_elev=60, arm_fwd=80, elbow=30, pitch=8, pz=z0),
        Key.at(0.22, hip_flex_l=70, knee_l=35, hip_flex_r=-10, knee_r=10, arm_elev=175, arm_fwd=90, elbow=0,
               arm_twist=0, spine_flex=0, pitch=18, pz=z0 + 0.55, py=1.0),
        Key.at(0.44, hip_flex_l=70, knee_l=10, hip_flex_r=-40, knee_r=0, ankle=30, arm_elev=178, pitch=105,
               spine_flex=-5, pz=z0 + 1.2, py=0.9),
        Key.at(0.7, hip_flex_l=10, hip_flex_r=-10, knee=0, arm_elev=178, spine_flex=-15, pitch=190,
               pz=z0 + 1.65, py=1.3),
    ), contact=True)


def flight(z0: float) -> Segment:
    """Push off the hands and rotate to upright in the air, body slightly arched."""
    return Segment("flight", 0.45, (
        Key.at(0.0, pitch=190),
        Key.at(0.2, hip_flex=-5, knee=5, ankle=20, arm_elev=175, spine_flex=-20, neck_flex=-10, pitch=265),
        Key.at(0.45, hip_flex=15, knee=15, ankle=10, arm_elev=165, spine_flex=-8, neck_flex=0, pitch=345),
    ), contact=False, airborne=True)


def landing(z0: float) -> Segment:
    """Touch down, absorb in the knees and hips, stand up with arms raised."""
    return Segment("landing", 0.8, (
        Key.at(0.0, pitch=348, px=0, py=0.95, pz=z0),
        Key.at(0.18, hip_flex=55, knee=70, ankle=-25, spine_flex=22, arm_elev=120, arm_fwd=90, pitch=352,
               py=0.75, pz=z0 + 0.15),
        Key.at(0.5, hip_flex=10, knee=10, ankle=-5, spine_flex=5, arm_elev=165, arm_fwd=60, pitch=360,
               py=0.92, pz=z0 + 0.22),
        Key.at(0.8, hip_flex=0, knee=0, ankle=0, spine_flex=0, neck_flex=0, arm_elev=170, arm_fwd=45,
               pitch=360, py=0.93, pz=z0 + 0.22),
    ))


def front_handspring(steps: int = 4) -> Move:
    speed, step_time = 4.5, 0.3
    z = speed * steps * step_time
    return Move("run, front handspring", "gymnastics",
                (run(steps, step_time, speed), handspring(z), flight(z), landing(z + 1.65 + 1.2)))
