"""Simulated capture sessions: athletes doing their sport in front of the virtual Vicon, with ground truth.

`simulate_session(out, sport, athletes, trials, seed)` writes one session folder per athlete (the session
manifest describes one athlete), each holding:

    session.toml                      the session manifest (mocap_ingest.manifest)
    <Athlete>_Static01.c3d            a standing calibration trial (A-pose, 3 s)
    <Athlete>_<Move>01.c3d ...        motion trials (Nexus-like C3D: mm, Z up, "Athlete01:" prefixes,
                                      one event per sub-motion start, label = sub-motion, context "General")
    <trial>.submotions.csv            sub-motion intervals: start_frame,end_frame,label (end inclusive)
    <trial>.truth.npz                 ground truth (format below)

plus `simulation.json` at the top: the seed, the fault configuration and every trial's files. The truth
file (format "sportscap.sim-truth", version 1; arrays in metres, Y up, SMPL joint order) holds: betas (S,),
poses (T, 24, 3) rotvec, trans (T, 3), joints (T, 24, 3), markers_true (T, K, 3) (noise-free marker
centres), marker_labels (K,), marker_vertex_ids (K,) and marker_offsets_m (K,) as placed,
layout_vertex_ids (K,), missing (T, K) (the file's gaps), occluded (T, K) (the physically hidden part),
swap_start / swap_stop (stop exclusive) / swap_a / swap_b, ghost_count (tracks), ghost_samples,
submotion_label / submotion_start / submotion_end (end inclusive) / submotion_variant, rate_hz, height_m,
body_model_id, body_model_digest, layout, athlete, trial, move, seed, faults (JSON).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import io
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from core.atomic import atomic_write, atomic_write_text
from core.errors import UserInputError
from simulate import faults as F
from simulate.athletes import Athlete, sample_athletes, trial_variation
from simulate.library import SUBMOTIONS, check_sport, static_move, trial_move
from simulate.motions import Clip, Move, realize_move
from simulate.poses import channels_to_poses, channels_to_root_rotvec
from simulate.vicon import AthleteRig, build_athlete_rig, camera_ring, pose_rig, camera_visibility

__all__ = ["SimulatedTrial", "SimulatedSession", "TrialTruth", "simulate_session", "simulate_trial",
           "load_truth", "TRUTH_FORMAT", "TRUTH_VERSION"]

log = logging.getLogger(__name__)

TRUTH_FORMAT = "sportscap.sim-truth"
TRUTH_VERSION = 1
_TRIAL_WORD = {"diving": "Dive", "boxing": "Round", "gymnastics": "Tumble"}
_WATER_Y = {"diving": 0.0}


@dataclass(frozen=True, eq=False)
class TrialTruth:
    """Ground truth of one simulated trial (see the module docstring for every array's meaning)."""

    arrays: dict[str, np.ndarray]

    def __getattr__(self, name: str) -> Any:
        try:
            v = self.arrays[name]
        except KeyError:
            raise AttributeError(name) from None
        return v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else v

    @property
    def swaps(self) -> tuple[F.Swap, ...]:
        a = self.arrays
        return tuple(F.Swap(int(s), int(e), str(x), str(y))
                     for s, e, x, y in zip(a["swap_start"], a["swap_stop"], a["swap_a"], a["swap_b"]))

    @property
    def submotions(self) -> tuple[tuple[str, int, int], ...]:
        """(label, start_frame, end_frame) with end inclusive."""
        a = self.arrays
        return tuple((str(l), int(s), int(e)) for l, s, e in zip(a["submotion_label"], a["submotion_start"],
                                                                 a["submotion_end"]))


@dataclass(frozen=True)
class SimulatedTrial:
    trial: str                 # trial name in the manifest, e.g. "Athlete01_Dive01"
    athlete: str
    kind: str                  # static | motion
    move: str
    num_frames: int
    c3d: Path
    truth: Path
    annotation: Path
    submotions: tuple[tuple[str, int, int], ...]   # (label, start, end inclusive)
    swaps: tuple[F.Swap, ...]
    gap_rate: float
    ghost_count: int

    def load_truth(self) -> TrialTruth:
        return load_truth(self.truth)


@dataclass(frozen=True)
class SimulatedSession:
    out_dir: Path
    sport: str
    seed: int
    marker_set: str
    faults: F.FaultConfig
    session_dirs: tuple[Path, ...]   # one per athlete, each with its session.toml
    athletes: tuple[Athlete, ...]
    trials: tuple[SimulatedTrial, ...]
    seconds: float                   # wall time of the generation

    @property
    def num_frames(self) -> int:
        return sum(t.num_frames for t in self.trials)


def load_truth(path: str | Path) -> TrialTruth:
    """Read a `.truth.npz` written by the simulator; refuses other formats and newer versions."""
    import zipfile

    from core.errors import MissingFileError
    from core.errors import newer_version_error

    if not Path(path).is_file():
        raise MissingFileError("no such ground-truth file", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise UserInputError(f"not a readable ground-truth .npz ({' '.join(str(exc).split())})", path=path) from None
    fmt = str(arrays.get("format", np.array(""))) if "format" in arrays else ""
    if fmt != TRUTH_FORMAT:
        raise UserInputError(f"not a simulation ground-truth file (format {fmt!r})", path=path)
    version = int(arrays["version"])
    if version > TRUTH_VERSION:
        raise newer_version_error("ground-truth file", version, str(TRUTH_VERSION), path=path)
    return TrialTruth(arrays)


def _heading_rotation(deg: float) -> np.ndarray:
    return Rotation.from_euler("y", deg, degrees=True).as_matrix()


def _contact_offset(low: np.ndarray, clip: Clip) -> np.ndarray:
    """(T,) vertical shift putting the lowest hand/foot point on the floor in contact frames; elsewhere
    linear between the neighbouring contact frames (adding a linear term keeps a flight ballistic) and
    constant before the first / after the last contact."""
    T = low.shape[0]
    c = clip.floor_y - low
    where = np.nonzero(clip.contact)[0]
    if where.size == 0:
        return np.zeros(T)
    out = np.interp(np.arange(T), where, c[where])
    return gaussian_filter1d(out, 2.0, mode="nearest")  # no steps where contact switches from feet to hands


@dataclass(frozen=True, eq=False)
class _Realized:
    clip: Clip
    poses: np.ndarray
    trans: np.ndarray
    posed: Any


def _realize(model, rig: AthleteRig, athlete: Athlete, move: Move, rate_hz: float, rng: np.random.Generator,
             still: bool) -> _Realized:
    var = trial_variation(athlete, len(move.segments), rng, still=still)
    clip = realize_move(move, rate_hz, var, rng)
    ch = dict(clip.channels)
    heading = 0.0 if still else float(rng.uniform(0.0, 360.0))
    ch["heading"] = np.full(clip.num_frames, heading)
    poses = channels_to_poses(ch)
    poses[:, 0] = channels_to_root_rotvec(ch)
    pelvis = np.stack([ch["px"], ch["py"], ch["pz"]], axis=1) @ _heading_rotation(heading).T
    pelvis[:, [0, 2]] += rng.uniform(-0.5, 0.5, size=2)  # where in the volume this trial happened
    import torch

    with torch.no_grad():
        j0 = model.rest_joints(torch.as_tensor(athlete.betas, dtype=model.dtype))[0].double().numpy()
    trans = pelvis - j0
    posed = pose_rig(rig, poses, athlete.betas, trans)
    dy = _contact_offset(posed.contact_low, clip)
    trans = trans + dy[:, None] * np.array([0.0, 1.0, 0.0])
    shift = dy[:, None, None] * np.array([0.0, 1.0, 0.0])
    posed = dataclasses.replace(posed, markers=posed.markers + shift, joints=posed.joints + shift,
                                capsules=posed.capsules + shift[:, :, None], contact_low=posed.contact_low + dy,
                                surface=posed.surface + shift)
    return _Realized(clip, poses, trans, posed)


def _apply_faults(rig: AthleteRig, r: _Realized, faults: F.FaultConfig, water_y: float | None,
                  rng: np.random.Generator, rest_markers: np.ndarray):
    T, K = r.posed.markers.shape[:2]
    occluded = np.zeros((T, K), bool)
    weights = None
    if faults.occlusion:
        m = r.posed.markers
        centre = np.nanmean(m.reshape(-1, 3), axis=0)
        extent = float(np.max(np.ptp(m[..., [0, 2]].reshape(-1, 2), axis=0)))
        cams = camera_ring(centre, max(5.0, 0.5 * extent + 4.0), float(m[..., 1].min()) + 1.2,
                           float(m[..., 1].max()) + 1.8)
        seen, counts = camera_visibility(rig, r.posed, cams, water_y=water_y)
        occluded = ~seen
        weights = 1.0 / (1.0 + counts)      # dropouts prefer markers few cameras see
    missing = F.add_dropouts(occluded, faults.gap_rate, faults.gap_median_frames, rng, weights)
    obs = F.add_noise(r.posed.markers, faults.noise_mm * 1e-3, rng)
    obs, missing, swaps = F.inject_swaps(obs, missing, rig.labels, F.neighbour_pairs(rest_markers),
                                         faults.swap_rate, faults.swap_frames, rng)
    obs[missing] = np.nan
    ghosts = F.make_ghosts(r.posed.markers, faults.ghost_rate, faults.ghost_frames, rng,
                           floor_y=float(np.min(r.clip.floor_y)))
    return obs, missing, occluded, swaps, ghosts


def _write_truth(path: Path, arrays: dict[str, Any]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())


def _csv(submotions: Sequence[tuple[str, int, int]]) -> str:
    return "start_frame,end_frame,label\n" + "".join(f"{s},{e},{l}\n" for l, s, e in submotions)


def simulate_trial(folder: Path, name: str, model, rig: AthleteRig, athlete: Athlete, move: Move, *,
                   rate_hz: float, faults: F.FaultConfig, seed_seq: np.random.SeedSequence, still: bool,
                   layout_name: str, layout_vertex_ids: np.ndarray, rest_markers: np.ndarray, sport: str,
                   seed: int, up_axis: str = "+Z") -> SimulatedTrial:
    """Realize one move for one athlete and write its C3D, annotation CSV and ground truth into `folder`.

    The motion and the faults draw from separate streams of `seed_seq`, so changing the fault settings
    leaves the motion (and the ground-truth poses) unchanged. `up_axis`: the lab frame the C3D is written in
    (the ground truth stays in the project's Y-up frame)."""
    from mocap_ingest.c3d_write import write_c3d
    from mocap_ingest.trial import Event

    motion_seq, fault_seq = seed_seq.spawn(2)
    r = _realize(model, rig, athlete, move, rate_hz, np.random.default_rng(motion_seq), still)
    water = None if still else _WATER_Y.get(sport)
    rng = np.random.default_rng(fault_seq)
    obs, missing, occluded, swaps, ghosts = _apply_faults(rig, r, faults, water, rng, rest_markers)
    T = r.clip.num_frames
    submotions = tuple((lab, a, b - 1) for lab, a, b in r.clip.phases if b > a)
    variants = [next((s.variant for s in move.segments if s.label == lab), "") for lab, _, _ in submotions]
    events = [Event(label=lab, context="General", frame=a, time_s=a / rate_hz) for lab, a, _ in submotions]
    c3d = folder / f"{name}.c3d"
    residuals = np.abs(rng.normal(0.0, 0.4e-3, size=(T, len(rig.labels)))) + 0.2e-3
    write_c3d(c3d, obs, rig.labels, rate_hz, subject=athlete.athlete_id, events=events, unlabeled=ghosts,
              residuals=residuals, marker_set=layout_name, is_static=still, up_axis=up_axis,
              unlabeled_labels=[f"*{i}" for i in range(ghosts.shape[1])])
    ann = folder / f"{name}.submotions.csv"
    atomic_write_text(ann, _csv(submotions))
    truth = folder / f"{name}.truth.npz"
    ghost_samples = int(np.isfinite(ghosts).all(-1).sum())
    _write_truth(truth, {
        "format": TRUTH_FORMAT, "version": TRUTH_VERSION, "rate_hz": rate_hz, "betas": athlete.betas,
        "poses": r.poses, "trans": r.trans, "joints": r.posed.joints, "markers_true": r.posed.markers,
        "marker_labels": np.array(rig.labels), "marker_vertex_ids": rig.vertex_ids,
        "marker_offsets_m": rig.offsets_m, "layout_vertex_ids": layout_vertex_ids, "missing": missing,
        "occluded": occluded,
        "swap_start": np.array([s.start for s in swaps], dtype=np.int64),
        "swap_stop": np.array([s.stop for s in swaps], dtype=np.int64),
        "swap_a": np.array([s.a for s in swaps], dtype=str), "swap_b": np.array([s.b for s in swaps], dtype=str),
        "ghost_count": ghosts.shape[1], "ghost_samples": ghost_samples,
        "submotion_label": np.array([s[0] for s in submotions]),
        "submotion_start": np.array([s[1] for s in submotions], dtype=np.int64),
        "submotion_end": np.array([s[2] for s in submotions], dtype=np.int64),
        "submotion_variant": np.array(variants), "height_m": athlete.height_m,
        "body_model_id": model.model_id, "body_model_digest": model.digest, "layout": layout_name,
        "athlete": athlete.athlete_id, "trial": name, "move": move.name, "seed": seed,
        "faults": json.dumps(dataclasses.asdict(faults)),
    })
    return SimulatedTrial(name, athlete.athlete_id, "static" if still else "motion", move.name, T, c3d, truth, ann,
                          submotions, swaps, float(missing.mean()) if missing.size else 0.0, ghosts.shape[1])


def _declared_marker_set(layout, layout_name: str, model, folder: Path) -> str:
    """session.toml's marker_set: a standard name as is; any other layout is saved beside the trials, so the
    session itself says which layout the fitter must use."""
    from body.markers import MARKER_SETS, MarkerLayout, save_layout

    if layout_name in MARKER_SETS:
        return layout_name
    if not isinstance(layout, MarkerLayout):  # a duck-typed layout object (tests): made for this model
        layout = MarkerLayout(name=str(layout_name), labels=tuple(layout.labels),
                              vertex_ids=np.asarray(layout.vertex_ids, np.int64),
                              offsets_m=np.asarray(layout.offsets_m, np.float64), rules=("",) * len(layout.labels),
                              model_id=model.arrays.model_id, model_digest=model.arrays.digest)
    save_layout(layout, folder / "marker-layout.json")
    return "marker-layout.json"


def _load_model(body_model):
    if hasattr(body_model, "forward") and hasattr(body_model, "subset"):
        return body_model
    from body.loaders import load_body_model

    return load_body_model(body_model)


def _generate(out, sport, athletes, trials, seed, model, layout, layout_name, faults, rate_hz, static,
              placement_jitter_m, date, height_fn, moves=None, up_axis="+Z", heights=None):
    """Athletes, rigs and trials of `simulate_session` (arguments as there, already checked and loaded)."""
    root = np.random.SeedSequence(seed)
    s_people, *s_each = root.spawn(1 + athletes)
    people = sample_athletes(athletes, sport, model.num_betas, height_fn, np.random.default_rng(s_people),
                             heights=heights)
    date = date or _dt.date(2026, 1, 1).isoformat()   # fixed: the same seed gives the same bytes
    all_trials: list[SimulatedTrial] = []
    session_dirs = []
    from mocap_ingest.manifest import ManifestTrial, SessionManifest, write_manifest

    for athlete, ss in zip(people, s_each):
        # Independent streams: marker placement, the trial programme, then one per trial (by position).
        s_place, s_plan, *s_trials = ss.spawn(2 + int(static) + trials)
        rig = build_athlete_rig(model, athlete.betas, tuple(layout.labels), np.asarray(layout.vertex_ids),
                                np.asarray(layout.offsets_m, dtype=np.float64), np.random.default_rng(s_place),
                                slide_m=placement_jitter_m)
        rng = np.random.default_rng(s_plan)
        rest = pose_rig(rig, np.zeros((1, model.num_joints, 3)), athlete.betas, np.zeros((1, 3))).markers[0]
        folder = out / f"{sport}-{athlete.athlete_id}"
        folder.mkdir(parents=True, exist_ok=True)
        plan = ([("Static01", static_move(), True)] if static else [])
        plan += [(f"{_TRIAL_WORD[sport]}{i + 1:02d}", moves[i % len(moves)] if moves else trial_move(sport, i, rng),
                  False) for i in range(trials)]
        mtrials = []
        for (short, move, still), s_trial in zip(plan, s_trials):
            name = f"{athlete.athlete_id}_{short}"
            st = simulate_trial(folder, name, model, rig, athlete, move, rate_hz=rate_hz,
                                faults=faults if not still else dataclasses.replace(faults, swap_rate=0.0),
                                seed_seq=s_trial, still=still, layout_name=layout_name,
                                layout_vertex_ids=np.asarray(layout.vertex_ids), rest_markers=rest, sport=sport,
                                seed=seed, up_axis=up_axis)
            all_trials.append(st)
            mtrials.append(ManifestTrial(name=name, files=(st.c3d.name,), kind=st.kind,
                                         annotation=st.annotation.name))
        manifest = SessionManifest(session_id=f"sim-{sport}-{seed}-{athlete.athlete_id}", date=date,
                                   athlete=athlete.athlete_id, sex=athlete.sex, sport=sport,
                                   marker_set=_declared_marker_set(layout, layout_name, model, folder),
                                   trials=tuple(mtrials), up_axis=up_axis,
                                   notes=f"simulated by sportscap (seed {seed}); ground truth in *.truth.npz")
        write_manifest(manifest, folder, overwrite=True)
        session_dirs.append(folder)
    return people, all_trials, session_dirs


def simulate_session(out_dir: str | Path, sport: str = "diving", athletes: int = 3, trials: int = 4, seed: int = 0,
                     *, marker_set: Any = "plug-in-gait-39", faults: F.FaultConfig | None = None,
                     body_model: Any = "default", rate_hz: float = 120.0, static: bool = True,
                     placement_jitter_m: float = 0.01, date: str | None = None,
                     overwrite: bool = False, moves: Sequence[Move] | None = None,
                     up_axis: str = "+Z", heights: Sequence[float] | None = None) -> SimulatedSession:
    """Simulate `athletes` athletes x (`static` calibration + `trials` motion trials) of `sport`.

    Deterministic for a given seed (and body model, layout). `faults=None` means the default FaultConfig;
    pass `FaultConfig.clean()` for perfect data. `marker_set` and `body_model` take names (or loaded
    objects, for tests). Refuses to write into a folder that already holds a simulation unless `overwrite`.
    `moves`: the motion trials cycle through these instead of the sport's programme (e.g.
    `library.gymnastics.multi_somersault(2)`). `up_axis`: the lab's up axis the C3D files are written in
    (and the manifest states); the ground truth stays Y-up. `heights`: each athlete's standing height, metres
    (default: drawn for the sport).
    """
    t_start = time.perf_counter()
    check_sport(sport)
    if not 1 <= athletes <= 99:
        raise UserInputError(f"athletes must be in 1..99, got {athletes}")
    if not 0 <= trials <= 99:
        raise UserInputError(f"trials must be in 0..99, got {trials}")
    if not 30 <= rate_hz <= 1000:
        raise UserInputError(f"rate_hz must be in 30..1000, got {rate_hz}")
    if heights is not None and (len(heights) != athletes or not all(1.0 <= float(h) <= 2.3 for h in heights)):
        raise UserInputError(f"heights must give {athletes} heights in 1.0..2.3 m, got {list(heights)}")
    faults = (F.FaultConfig() if faults is None else faults).validate()
    from mocap_ingest.axes import parse_axis

    up_axis = parse_axis(up_axis)
    out = Path(out_dir)
    index = out / "simulation.json"
    if index.exists() and not overwrite:
        raise UserInputError("a simulated session already exists here", path=out, hint="pass --force to replace it")
    model = _load_model(body_model)
    from body.markers import resolve_layout

    layout = resolve_layout(marker_set, model.arrays)  # a name, a file or a MarkerLayout; made for this model
    layout_name = marker_set if isinstance(marker_set, str) else layout.name
    import torch

    def height_fn(b: np.ndarray) -> float:
        with torch.no_grad():
            return float(model.height(torch.as_tensor(b, dtype=model.dtype)))

    # Many small batched torch ops: one thread is 3x faster than two here (measured: a 3-athlete diving
    # session 2.4 s vs 8 s wall on the 2-core lab machine), so pin it for the generation and restore after.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        people, all_trials, session_dirs = _generate(out, sport, athletes, trials, seed, model, layout, layout_name,
                                                     faults, rate_hz, static, placement_jitter_m, date, height_fn,
                                                     moves=tuple(moves) if moves else None, up_axis=up_axis,
                                                     heights=heights)
    finally:
        torch.set_num_threads(threads)
    seconds = time.perf_counter() - t_start
    atomic_write_text(index, json.dumps({
        "format": "sportscap.simulation", "version": 1, "sport": sport, "seed": seed, "marker_set": layout_name,
        "rate_hz": rate_hz, "up_axis": up_axis, "faults": dataclasses.asdict(faults), "body_model": model.model_id,
        "body_model_digest": model.digest, "submotions": list(SUBMOTIONS[sport]),
        "sessions": [str(p.relative_to(out)) for p in session_dirs],
        "trials": [{"trial": t.trial, "athlete": t.athlete, "kind": t.kind, "move": t.move, "frames": t.num_frames,
                    "c3d": str(t.c3d.relative_to(out)), "truth": str(t.truth.relative_to(out)),
                    "annotation": str(t.annotation.relative_to(out))} for t in all_trials],
    }, indent=1) + "\n")
    log.info("simulated %d trials (%d frames) in %.1f s", len(all_trials), sum(t.num_frames for t in all_trials),
             seconds)
    return SimulatedSession(out, sport, seed, layout_name, faults, tuple(session_dirs), people, tuple(all_trials),
                            seconds)
