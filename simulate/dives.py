"""Dives from the FINA grammar (`parsing/schemas/diving.toml`): attributes -> a keyframed `Move`, and data sets of
many athletes doing them, for training and benchmarking the action parser.

`dive_move(attrs)` builds take-off (standing, or a handstand for armstand dives), the somersaults in the dive's
position (A straight, B pike, C tuck; D free = pike opening then straight twisting), the twists and a head-first
entry. Rotation sense and travel follow the group: forward (+ rotation, travel away from the board), back (-, back
away from the board), reverse (-, travel away), inward (+, travel back toward the board), so back/reverse and
forward/inward differ only in where the body travels while it rotates. Flight time follows from the rotation
needed in the dive's position; the board height (1, 3, 5, 7.5 or 10 m) is the one that makes that flight a
realistic take-off. Execution errors: under/over-rotation at the entry, a twist short or long, late or early
opening (segment timing), plus the athlete's own style (`athletes.trial_variation`).

`FEASIBLE` is the set of dives generated: every group, 1.5-4.5 somersaults (1-3 for armstand), 0-3.5 twists,
positions where the dive is done (see `feasible_dives`). Flying dives and armstand twisting dives are in the
grammar but not simulated.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from parsing.schema import Schema, load_schema
from simulate.library.diving import LINE, PIKE, STRAIGHT_ARMS_IN, TUCK
from simulate.motions import GRAVITY, Key, Move, Segment

__all__ = ["dive_move", "feasible_dives", "DiveTrial", "realize_dive", "BOARDS", "fit_parse_data", "FitDataReport"]

BOARDS = (1.0, 3.0, 5.0, 7.5, 10.0)
STRAIGHT = dict(hip_flex=0, knee=0, ankle=40, spine_flex=-6, neck_flex=-4, arm_elev=12, arm_fwd=0, elbow=5,
                arm_twist=0, hip_abd=0)
SHAPES = {"A": STRAIGHT, "B": PIKE, "C": TUCK, "D": PIKE}
# Somersault rate in the closed shape, turns per second (tuck fastest; straight slowest).
RATE = {"A": 1.15, "B": 1.9, "C": 2.5, "D": 1.9}
TWIST_RATE = 2.6          # twists per second in the straight twisting shape
HANDSTAND = dict(hip_flex=0, knee=0, ankle=30, spine_flex=-8, neck_flex=-20, arm_elev=178, arm_fwd=90, elbow=0,
                 arm_twist=0, hip_abd=0)


def _halves(v: str) -> int:
    return int(round(float(v) * 2))


def feasible_dives(schema: Schema | None = None) -> list[dict[str, str]]:
    """The attribute sets the data sets draw from (all valid in `schema`):

    groups 1-4: 1.5, 2.5, 3.5, 4.5 somersaults; tuck (C) up to 4.5 forward/inward, 3.5 back/reverse; pike (B) up to
    4.5 forward/inward, 3.5 back/reverse; straight (A) up to 2.5 (1.5 inward). Group 5: 1.5 somersaults with 0.5-3.5
    twists free (D), 2.5 somersaults with 0.5-2.5 twists pike (B), every direction. Group 6: armstand forward, back,
    reverse with 1, 2, 3 somersaults: tuck all, pike up to 2, straight 1.
    """
    schema = schema or load_schema("diving")
    out = []

    def add(**a):
        full = dict(armstand="no", flying="no", twists="0") | a
        schema.encode(full)          # the generator only makes dives the grammar has
        out.append(schema.check(full))

    for d in ("forward", "back", "reverse", "inward"):
        deep = 9 if d in ("forward", "inward") else 7
        for h in (3, 5, 7, 9):
            for pos, top in (("C", deep), ("B", deep), ("A", 3 if d == "inward" else 5)):
                if h <= top:
                    add(direction=d, somersaults=f"{h / 2:g}", position=pos)
        for h, pos, tmax in ((3, "D", 7), (5, "B", 5)):
            for tw in range(1, tmax + 1):
                add(direction=d, somersaults=f"{h / 2:g}", twists=f"{tw / 2:g}", position=pos)
    for d in ("forward", "back", "reverse"):
        for h in (2, 4, 6):
            for pos, top in (("C", 6), ("B", 4), ("A", 2)):
                if h <= top:
                    add(direction=d, armstand="yes", somersaults=f"{h / 2:g}", position=pos)
    return out


@dataclass(frozen=True)
class Errors:
    """Execution errors of one dive, degrees: entry short (-) or long (+), twist short or long."""

    entry_deg: float = 0.0
    twist_deg: float = 0.0


def _flight_board(flight: float, armstand: bool) -> float:
    """The board whose height makes `flight` seconds a realistic take-off (vertical speed nearest 4 m/s; an
    armstand drops from a 5-10 m platform with little lift)."""
    want = 1.0 if armstand else 4.0
    boards = (5.0, 7.5, 10.0) if armstand else BOARDS
    # pelvis from take-off height board + 1.0 to 1.35 m at the entry key: v0 = (1.35 - y0) / t + g t / 2
    v0 = np.array([(1.35 - (b + 1.0)) / flight + 0.5 * GRAVITY * flight for b in boards])
    return float(boards[int(np.argmin(np.abs(v0 - want)))])


def dive_move(attrs: Mapping[str, str], errors: Errors = Errors()) -> Move:
    """The keyframed move of one dive (attributes as `parsing.schema` gives them)."""
    d, pos = attrs["direction"], attrs["position"]
    arm = attrs["armstand"] == "yes"
    halves, tw = _halves(attrs["somersaults"]), _halves(attrs["twists"])
    s = 1 if d in ("forward", "inward") else -1         # rotation sense
    travel = 1 if d in ("forward", "reverse") else -1   # away from (+) or toward (-) the board's side
    p0 = 180.0 if arm else 0.0
    total = 180.0 * halves + errors.entry_deg * s        # somersault rotation, degrees
    shape = SHAPES[pos]
    twist_total = 180.0 * tw + (errors.twist_deg if tw else 0.0)
    t_twist = tw / 2 / TWIST_RATE
    rot_twist = min(120.0 + 50.0 * tw, max(total - 200.0, 0.0)) if tw else 0.0   # rotation while twisting
    t_som = 0.45 + (total - rot_twist) / 360.0 / RATE[pos]
    flight = t_som + (t_twist + 0.15 if tw else 0.0)
    board = _flight_board(flight, arm)
    pelvis = board + (0.75 if arm else 0.93)
    name = f"{attrs['direction']} {attrs['somersaults']} som {attrs['twists']} tw {pos}{' armstand' if arm else ''}"
    if arm:
        take_off = Segment("take-off", 1.0, (
            Key.at(0.0, **HANDSTAND, pitch=p0, twist=0, px=0, py=pelvis, pz=0),
            Key.at(0.7, **HANDSTAND, pitch=p0 + s * 4, py=pelvis),
            Key.at(1.0, **(HANDSTAND | dict(hip_flex=25 if pos != "A" else 0, spine_flex=5)), pitch=p0 + s * 14,
                   py=pelvis + 0.05, pz=0.05 * travel),
        ), contact=True, floor_y=board)
        start = p0 + s * 14
    else:
        lean = 18.0
        take_off = Segment("take-off", 0.95, (
            Key.at(0.0, hip_flex=0, knee=0, ankle=0, spine_flex=0, neck_flex=0, arm_elev=8, arm_fwd=0, elbow=5,
                   arm_twist=0, pitch=0, twist=0, px=0, py=pelvis, pz=0),
            Key.at(0.3, hip_flex=0, knee=0, ankle=22, arm_elev=165, arm_fwd=70, elbow=10, py=pelvis + 0.04),
            Key.at(0.6, hip_flex=62, knee=85, ankle=-22, spine_flex=28 if s > 0 else 10, arm_elev=35, arm_fwd=-60,
                   elbow=15, pitch=s * lean * 0.4, py=pelvis - 0.3),
            Key.at(0.95, hip_flex=0, knee=0, ankle=35, spine_flex=0, arm_elev=165, arm_fwd=90, elbow=5,
                   pitch=s * lean, py=pelvis + 0.1, pz=0.05 * travel),
        ), contact=True, floor_y=board)
        start = s * lean
    end = p0 + s * total                       # the entry pitch (head first: 180 mod 360, before errors)
    rot_left = end - start - s * 24            # to 6 degrees short of vertical at the entry key, 18 more in entry
    if tw:
        pre = rot_left - s * rot_twist
        open_shape = dict(hip_flex=40 if pos != "A" else 0, knee=0, spine_flex=10, arm_elev=120, arm_fwd=80, elbow=40)
        segs = [Segment("somersault", t_som, (
            Key.at(0.0, pitch=start + s * 8, twist=0),
            Key.at(min(0.22, 0.4 * t_som), **shape, pitch=start + 0.2 * pre),
            Key.at(max(t_som - 0.15, 0.5 * t_som), **shape, pitch=start + 0.85 * pre),
            Key.at(t_som, **open_shape, pitch=start + pre),
        ), contact=False, airborne=True, variant=SHAPE_NAMES[pos]),
            Segment("twist", t_twist + 0.15, (
                Key.at(0.1, **STRAIGHT_ARMS_IN, pitch=start + pre + 0.2 * s * rot_twist, twist=0.1 * twist_total),
                Key.at(t_twist, **STRAIGHT_ARMS_IN, pitch=start + pre + 0.8 * s * rot_twist, twist=0.9 * twist_total),
                Key.at(t_twist + 0.15, hip_flex=10, arm_elev=150, arm_fwd=90, elbow=20, arm_twist=0,
                       pitch=start + rot_left, twist=twist_total),
            ), contact=False, airborne=True, variant="straight")]
    else:
        kick = dict(hip_flex=35, knee=30 if pos == "C" else 0, spine_flex=10, neck_flex=0, arm_elev=150, arm_fwd=90,
                    elbow=20, arm_twist=0)
        segs = [Segment("somersault", t_som, (
            Key.at(0.0, pitch=start + s * 8),
            Key.at(min(0.22, 0.4 * t_som), **shape, pitch=start + 0.14 * rot_left),
            Key.at(max(t_som - 0.2, 0.5 * t_som), **shape, pitch=start + 0.8 * rot_left),
            Key.at(t_som, **kick, pitch=start + 0.92 * rot_left),
        ), contact=False, airborne=True, variant=SHAPE_NAMES[pos])]
    entry = Segment("entry", 0.3, (
        Key.at(0.0, py=1.35, pz=travel * (1.3 + 0.1 * halves), px=0),
        Key.at(0.12, **LINE, pitch=end - s * 6, twist=twist_total),
        Key.at(0.3, **LINE, pitch=end + s * 3, twist=twist_total),
    ), contact=False)
    return Move(name, "diving", (take_off, *segs, entry))


SHAPE_NAMES = {"A": "straight", "B": "pike", "C": "tuck", "D": "pike"}


@dataclass(frozen=True, eq=False)
class DiveTrial:
    """One realized dive: attributes, SMPL poses (T, 24, 3) with the root rotation, pelvis-rooted trans (T, 3),
    joints (T, 24, 3) metres Y-up, the athlete and the frame rate."""

    attrs: dict[str, str]
    athlete: str
    poses: np.ndarray
    trans: np.ndarray
    joints: np.ndarray
    rate_hz: float
    board_m: float


def realize_dive(attrs: Mapping[str, str], athlete, shape, rng: np.random.Generator, rate_hz: float = 60.0,
                 error_deg: float = 8.0) -> DiveTrial:
    """One dive by `athlete` (simulate.athletes.Athlete) on `shape` (body.kinematics.BodyShape): channels ->
    poses -> joints by forward kinematics (no markers, no fit: the fast path of the data set)."""
    from body.kinematics import chain_transforms
    from body.rotations import rotvec_to_rotmat
    from simulate.athletes import trial_variation
    from simulate.motions import realize_move
    from simulate.poses import channels_to_poses, channels_to_root_rotvec

    err = Errors(entry_deg=float(rng.normal(0.0, error_deg)), twist_deg=float(rng.normal(0.0, error_deg * 1.5)))
    move = dive_move(attrs, err)
    var = trial_variation(athlete, len(move.segments), rng)
    clip = realize_move(move, rate_hz, var, rng)
    ch = dict(clip.channels)
    heading = float(rng.uniform(0.0, 360.0))
    ch["heading"] = np.full(clip.num_frames, heading)
    poses = channels_to_poses(ch)
    poses[:, 0] = channels_to_root_rotvec(ch)
    c, s_ = np.cos(np.radians(heading)), np.sin(np.radians(heading))
    R = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    rest = shape.rest_joints(athlete.betas)
    trans = np.stack([ch["px"], ch["py"], ch["pz"]], axis=1) @ R.T - rest[0]
    _, pj = chain_transforms(rotvec_to_rotmat(poses), np.asarray(shape.model.parents), rest)
    board = next(sg.floor_y for sg in move.segments if sg.contact)
    return DiveTrial(dict(attrs), athlete.athlete_id, poses, trans, pj + trans[:, None], float(rate_hz), board)


def sample_dives(n_athletes: int, dives: Sequence[Mapping[str, str]], shape, seed: int, *, per_dive: int = 1,
                 rate_hz: float = 60.0, first_athlete: int = 0) -> list[DiveTrial]:
    """Every athlete does every dive `per_dive` times. Athletes are drawn from `seed` (ids count from
    `first_athlete` + 1, so two calls with different seeds give disjoint athletes when ids are kept apart)."""
    from simulate.athletes import sample_athletes

    rng = np.random.default_rng(seed)
    people = sample_athletes(n_athletes, "diving", shape.num_betas, shape.height, rng)
    out = []
    for k, a in enumerate(people):
        a = dataclasses.replace(a, athlete_id=f"Athlete{first_athlete + k + 1:02d}")
        for attrs in dives:
            for _ in range(per_dive):
                out.append(realize_dive(attrs, a, shape, rng, rate_hz))
    return out


def dive_motion(trial: DiveTrial):
    """The dive as a `parsing.features.Motion` (what a perfect fit would hand over)."""
    from parsing.features import Motion

    return Motion(trial.poses, trial.trans, None, np.ones(len(trial.poses), bool), trial.rate_hz,
                  f"{trial.athlete}:{trial.attrs}", "truth")


_LR = [(1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21), (22, 23)]


def degrade(motion, rng: np.random.Generator, *, gap_rate: float = 0.1, gap_frames: int = 12,
            swap_rate: float = 0.05, swap_frames: int = 15):
    """A motion as a poor capture would leave it: spans of invalid frames (gaps, `gap_rate` of the frames, runs
    of about `gap_frames`) and spans where the left and right limbs trade places (`swap_rate` of the frames in
    runs of about `swap_frames`: a label swap the fitter followed). Rotations of swapped joints are mirrored
    (x, -y, -z) as the other side's would be."""
    T = len(motion.poses)
    poses = motion.poses.copy()
    valid = motion.valid.copy()

    def spans(rate, length):
        n = rng.poisson(rate * T / max(length, 1))
        for _ in range(int(n)):
            ln = max(1, int(rng.integers(length // 2, length * 3 // 2 + 1)))
            s = int(rng.integers(0, max(1, T - ln)))
            yield slice(s, s + ln)

    for sl in spans(gap_rate, gap_frames):
        valid[sl] = False
    valid[0] = valid[-1] = True        # the ends stay: the trial's start and end are where it was cut
    for sl in spans(swap_rate, swap_frames):
        a, b = zip(*_LR)
        left, right = poses[sl][:, list(a)].copy(), poses[sl][:, list(b)].copy()
        flip = np.array([1.0, -1.0, -1.0])
        poses[sl, list(a)] = right * flip
        poses[sl, list(b)] = left * flip
    poses[~valid] = np.nan
    return dataclasses.replace(motion, poses=poses, valid=valid)


def simulate_parse_data(out=None, *, athletes: int = 8, seed: int = 0, first_athlete: int = 0, per_dive: int = 1,
                        dives: Sequence[Mapping[str, str]] | None = None, rate_hz: float = 60.0):
    """A `parsing.data.ParseData` of `athletes` simulated athletes doing every feasible dive (`per_dive` times),
    through the fast path (forward kinematics of the simulated poses); written to `out` when given."""
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from core.errors import UserInputError
    from parsing.data import ParseData, write_data
    from parsing.features import motion_features

    if not 1 <= athletes <= 99 or per_dive < 1:
        raise UserInputError(f"athletes must be in 1..99 and repeats >= 1, got {athletes}, {per_dive}")
    schema = load_schema("diving")
    dives = feasible_dives(schema) if dives is None else [schema.check(d) for d in dives]
    shape = BodyShape.from_model(load_body_arrays("default"))
    trials = sample_dives(athletes, dives, shape, seed, per_dive=per_dive, rate_hz=rate_hz, first_athlete=first_athlete)
    data = ParseData.build(schema, [(motion_features(dive_motion(t)), t.attrs, t.athlete, "direct") for t in trials])
    if out is not None:
        write_data(out, data)
    return data


@dataclass(frozen=True)
class FitDataReport:
    """What `fit_parse_data` did: the data set, dives fitted, frames, and wall time per stage (seconds)."""

    data: object                     # parsing.data.ParseData
    dives: int
    frames: int
    seconds: dict[str, float]        # simulate, ingest, fit, features

    @property
    def seconds_per_dive(self) -> float:
        return sum(self.seconds.values()) / max(self.dives, 1)


def fit_parse_data(out=None, *, work, athletes: int = 3, seed: int = 0, dives: Sequence[Mapping[str, str]] | None = None,
                   faults=None, rate_hz: float = 120.0, with_truth: bool = False, max_trials: int = 99,
                   progress=None) -> FitDataReport:
    """A parsing data set through the real pipeline, with the library calls the CLI makes: `simulate_session`
    (C3D files of `athletes` athletes with the simulator's faults, `faults=None`: the default FaultConfig) ->
    `mocap_ingest.actions.ingest` into the store `work`/store -> `fit.fit_store` (stage 1 per athlete, the
    compiled stage-2 solver) -> each fit's poses read back as `parse run` reads a fit (`read_motion`). Rows have
    source "fit"; `with_truth` adds the same dives' simulator ground-truth poses as rows with source "truth"
    (a paired comparison of fitted vs perfect poses).

    A session holds at most `max_trials` motion trials per athlete, so the dives are split into sessions of
    fewer dives, each with its own seed (seed * 100 + part): athletes differ between parts, and athlete names
    carry the part's seed. Every dive is done once per athlete of its part."""
    import time
    from pathlib import Path

    from core.errors import UserInputError
    from fit import fit_store
    from mocap_ingest.actions import ingest
    from mocap_ingest.store import Store
    from parsing.data import ParseData, write_data
    from parsing.features import motion_features, read_motion
    from simulate.session import simulate_session

    if not 1 <= athletes <= 99 or not 1 <= max_trials <= 99:
        raise UserInputError(f"athletes and max_trials must be in 1..99, got {athletes}, {max_trials}")
    schema = load_schema("diving")
    dives = feasible_dives(schema) if dives is None else [schema.check(d) for d in dives]
    moves = [dataclasses.replace(dive_move(d), name=schema.encode(d)) for d in dives]
    by_label = {schema.encode(d): dict(d) for d in dives}
    parts = np.array_split(np.arange(len(moves)), -(-len(moves) // max_trials))
    work = Path(work)
    store = work / "store"
    secs = {"simulate": 0.0, "ingest": 0.0, "fit": 0.0, "features": 0.0}
    items, frames = [], 0
    for p, idx in enumerate(parts):
        part_seed = seed * 100 + p
        t0 = time.perf_counter()
        sim = simulate_session(work / f"sim-{part_seed}", "diving", athletes=athletes, trials=len(idx),
                               seed=part_seed, moves=[moves[i] for i in idx], faults=faults, rate_hz=rate_hz,
                               overwrite=True)
        t1 = time.perf_counter()
        rep = ingest(list(sim.session_dirs), store=store)
        if not rep.ok:
            raise UserInputError(f"{len(rep.failed)} simulated files failed to ingest: {rep.failed[0].error}")
        t2 = time.perf_counter()
        truth_of = {t.trial: t for t in sim.trials}
        sids = sorted({t.session_id for r in rep.results for t in r.trials})
        outcomes = [o for sid in sids for o in fit_store(store, sid)]
        t3 = time.perf_counter()
        with Store.open(store, create=False) as st:
            for o in outcomes:
                rec = st.trial(o.trial_id)
                simt = truth_of.get(rec.name)
                if rec.kind == "static" or simt is None or simt.kind == "static":
                    continue
                attrs = by_label[simt.move]
                who = f"s{part_seed}-{simt.athlete}"
                items.append((motion_features(read_motion(st.fit_path(o.fit_id))), attrs, who, "fit"))
                frames += o.frames
                if with_truth:  # the simulator's poses of the same dive, read as `parse run` reads a .truth.npz
                    items.append((motion_features(read_motion(simt.truth)), attrs, who, "truth"))
        t4 = time.perf_counter()
        for k, dt in zip(secs, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            secs[k] += dt
        if progress:
            progress(p + 1, len(parts), sum(1 for it in items if it[3] == "fit"))
    data = ParseData.build(schema, items)
    if out is not None:
        write_data(out, data)
    return FitDataReport(data, sum(1 for it in items if it[3] == "fit"), frames, secs)
