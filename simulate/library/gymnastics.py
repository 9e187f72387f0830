"""Floor tumbling: a short run, a front handspring (hands on the floor, body inverted), flight, landing.

Heading frame: the gymnast runs along +Z on the floor (y = 0). Pitch is the forward rotation: 0 upright,
~180 in the handstand, 360 upright again on landing.
"""
from __future__ import annotations

from simulate.motions import Key, Move, Segment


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


# Tucked somersault shape (as a gymnast's: hips and knees closed, hands on the shins).
_TUCK = dict(hip_flex=125, knee=135, ankle=30, spine_flex=35, neck_flex=15, arm_elev=100, arm_fwd=80, elbow=60,
             arm_twist=0)


def multi_somersault(turns: int = 2, back: bool = True, jumps: int = 1, stand_s: float = 0.3,
                     turn_s: float = 0.45, pit_s: float = 0.0) -> Move:
    """Multiple somersaults, tucked: `jumps` jumps of `turns` somersaults each (a double back for turns=2;
    jumps > 1 is a trampoline routine, a short bounce between jumps), landed on the spot.

    Most of such a trial is in the air turning through every direction: only `stand_s` of standing before
    the first jump, the bounces and the landing are upright. `turn_s`: flight seconds per somersault
    (0.45 a floor gymnast, 0.7 on a trampoline). `pit_s` > 0: the last jump lands on the back in a foam pit
    (how new multiple somersaults are learnt) and the gymnast lies there `pit_s` seconds until the capture
    stops.
    """
    s = -1 if back else 1
    air = turn_s * turns
    segs = [Segment("run", stand_s + 0.35, (
        Key.at(0.0, hip_flex=0, knee=0, arm_elev=10, pitch=0, px=0, py=0.93, pz=0),
        Key.at(stand_s, hip_flex=0, knee=0, arm_elev=10, pitch=0),
        Key.at(stand_s + 0.2, hip_flex=50, knee=70, ankle=-20, spine_flex=20, arm_elev=20, arm_fwd=-50,
               pitch=s * -4, py=0.72),
        Key.at(stand_s + 0.35, hip_flex=0, knee=0, ankle=30, arm_elev=170, arm_fwd=90, pitch=s * 12, py=0.98),
    ))]
    for j in range(jumps):
        p0 = s * 360 * turns * j
        z = -0.4 * s * (j + 1)        # drifts the way it rotates
        segs.append(Segment("flight", air, (
            Key.at(0.0, pitch=p0 + s * 20),
            Key.at(0.15, **_TUCK, pitch=p0 + s * 80),
            Key.at(air - 0.12, **_TUCK, pitch=p0 + s * (360 * turns - 60)),
            Key.at(air, hip_flex=40, knee=40, ankle=10, spine_flex=10, arm_elev=150, arm_fwd=90, elbow=10,
                   pitch=p0 + s * (360 * turns - 12)),
        ), contact=False, airborne=True, variant="tuck"))
        p1 = p0 + s * 360 * turns
        if j + 1 < jumps:             # bounce: upright for a moment, straight into the next jump
            segs.append(Segment("landing", 0.3, (
                Key.at(0.0, pitch=p1 - s * 8, px=0, py=0.9, pz=z),
                Key.at(0.12, hip_flex=30, knee=35, arm_elev=60, arm_fwd=-40, pitch=p1 - s * 4, py=0.8, pz=z),
                Key.at(0.3, hip_flex=0, knee=0, ankle=30, arm_elev=170, arm_fwd=90, pitch=p1 + s * 12, py=0.98, pz=z),
            )))
        elif pit_s > 0:               # on the back in the pit (a back somersault lands face up)
            lie = p1 + s * 80
            segs.append(Segment("landing", 0.3 + pit_s, (
                Key.at(0.0, pitch=p1 - s * 8, px=0, py=0.9, pz=z),
                Key.at(0.3, hip_flex=30, knee=40, arm_elev=120, arm_fwd=60, pitch=lie, py=0.2, pz=z - 0.5 * s),
                Key.at(0.3 + pit_s, hip_flex=25, knee=35, arm_elev=110, arm_fwd=60, pitch=lie, py=0.2,
                       pz=z - 0.5 * s),
            )))
        else:
            segs.append(Segment("landing", 0.45, (
                Key.at(0.0, pitch=p1 - s * 8, px=0, py=0.9, pz=z),
                Key.at(0.15, hip_flex=55, knee=70, ankle=-25, spine_flex=22, arm_elev=120, arm_fwd=90,
                       pitch=p1, py=0.72, pz=z),
                Key.at(0.45, hip_flex=5, knee=5, spine_flex=3, arm_elev=160, arm_fwd=60, pitch=p1, py=0.92, pz=z),
            )))
    what = (f"{turns} {'back' if back else 'front'} somersaults tuck" + (f" x{jumps} jumps" if jumps > 1 else "")
            + (" into the pit" if pit_s > 0 else ""))
    return Move(what, "gymnastics", tuple(segs))


def floor_roll(rolls: int = 2, lie_s: float = 0.6) -> Move:
    """Lying on the floor and rolling sideways `rolls` times (a body that is never upright)."""
    roll_s = 0.9
    keys = [Key.at(0.0, hip_flex=0, knee=0, arm_elev=175, arm_fwd=90, elbow=0, pitch=90, twist=0, px=0, py=0.12,
                   pz=0)]
    keys.append(Key.at(lie_s, pitch=90, twist=0, px=0))
    for i in range(1, rolls + 1):
        keys.append(Key.at(lie_s + i * roll_s, pitch=90, twist=360 * i, px=0.5 * i))
    keys.append(Key.at(2 * lie_s + rolls * roll_s, pitch=90, twist=360 * rolls, px=0.5 * rolls))
    return Move(f"floor roll x{rolls}", "gymnastics", (Segment("landing", 2 * lie_s + rolls * roll_s, tuple(keys)),))
