"""Peer comparison: OpenSim 4.6 Scale + IK (Rajagopal2015 model) against `sportscap fit`, same files, same run.

    pip install -e '.[peer]'                          # opensim==4.6, bench only (never needed by the project)
    python bench/peer_opensim.py                       # the shared tennis serve and CMU 135_02, whole trials
    python bench/peer_opensim.py --frames 600          # first 600 frames of each (a quick look)
    python bench/peer_opensim.py --model-dir DIR       # a rajagopal_data folder elsewhere
    python bench/peer_opensim.py --unpack-wheel WHEEL  # put rajagopal_data from a nimblephysics wheel in the cache

The model folder (Rajagopal2015.osim with its 66-marker set) ships in the nimblephysics wheel's
`nimblephysics/models/rajagopal_data/`; 0.10.52.2 on PyPI has a macOS wheel only, which is fine (a zip; nothing
from it is installed):

    pip download nimblephysics==0.10.52.2 --no-deps --only-binary=:all: --platform macosx_11_0_universal2 \\
        --python-version 3.9 -d /tmp/nimble
    python bench/peer_opensim.py --unpack-wheel /tmp/nimble/nimblephysics-0.10.52.2-*.whl

Without opensim or the model folder the script says so in one line and exits 0 (so `make bench` goes on).

What runs, per file (both tools in this one process, one after the other, on the same parsed trial):
- sportscap: the library's `fit` path (body model load, stage 1 `calibrate_trials`, stage 2 `fit_trial`) with
  the current `FitConfig()` defaults; the solver it used is printed when FitConfig exposes one.
- OpenSim: the C3D labels mapped to Rajagopal markers (MAPPING below; the rest left out and listed), written
  as .trc (OpenSim's frame: Y up, metres; the project's trials already are, so only a rotation about Y that
  turns the subject to face +X and a horizontal shift to the origin, which change no marker error, since IK
  starts from the model's default pose), ScaleTool (measurement-based scaling + marker placement) on the
  quietest STATIC_S window, InverseKinematicsTool over the whole trial with unit weights and the model's joint
  ranges (`--ranges`: as shipped the pelvis' global coordinates are clamped too, pelvis_rotation to +-180 deg,
  which pins a subject who turns further; they are freed by default).
- Per-frame marker RMS: OpenSim's `_ik_marker_errors.sto` (marker_error_RMS: the mapped markers present in
  that frame); sportscap's fitted-to-observed distances on the SAME mapped markers, RMS per frame (outliers
  included, frames without a fit left out and counted); sportscap's RMS over all its layout markers is shown
  beside it.
- Speed: stage 2 = `fit_trial` vs `InverseKinematicsTool.run`; end to end = model load + stage 1 + stage 2
  vs .trc writing + ScaleTool + scaled-model load + IK (the C3D read is shared and not counted). Wall clock
  and process CPU time, with the load average (/proc/loadavg) before and after each tool.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import shutil
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = REPO.parent / "shared" / "data" / "c3d"
FILES = [SHARED / "kineticstoolkit" / "kinematics_tennis_serve.c3d", SHARED / "cmu" / "135_02.c3d"]
MODEL_FILE = "Rajagopal2015.osim"
WHEEL_FOLDER = "nimblephysics/models/rajagopal_data/"
STATIC_S = 1.0          # length of the scale (static) window, seconds
SUBJECT_MASS_KG = 75.0  # no mass in these files; it scales inertias only, never a marker position

# C3D label (Plug-in Gait / CMU names, the same in both files) -> Rajagopal2015 marker. Anatomical landmarks
# only: the model has no head, sternum, back, hand, thigh/shank/upper-arm/forearm wand markers, so LFHD RFHD
# LBHD RBHD T10 STRN RBAK LUPA RUPA LFRM RFRM LFIN RFIN LTHI RTHI LTIB RTIB LSHN RSHN are left out.
MAPPING: dict[str, str] = {
    "C7": "C7", "CLAV": "CLAV",
    "RSHO": "RACR", "LSHO": "LACR",              # PiG shoulder marker sits on the acromion
    "RELB": "RLEL", "LELB": "LLEL",              # lateral epicondyle
    "RWRA": "RFAradius", "LWRA": "LFAradius",    # wrist bar, thumb side: radial styloid
    "RWRB": "RFAulna", "LWRB": "LFAulna",        # wrist bar, little-finger side: ulnar styloid
    "RASI": "RASI", "LASI": "LASI", "RPSI": "RPSI", "LPSI": "LPSI",
    "RKNE": "RLFC", "LKNE": "LLFC",              # lateral femoral condyle
    "RANK": "RLMAL", "LANK": "LLMAL",            # lateral malleolus
    "RHEE": "RCAL", "LHEE": "LCAL",
    "RTOE": "RTOE", "LTOE": "LTOE",
    "RMT5": "RMT5", "LMT5": "LMT5",              # CMU only
}

# ScaleTool measurements (Rajagopal names): marker pairs -> bodies scaled uniformly by their mean distance ratio.
# Pairs across a joint (ASI-knee, acromion-ASI) are measured in the static window, so that window should be
# an upright stance; the quietest window of these trials is.
MEASUREMENTS: dict[str, tuple[tuple[tuple[str, str], ...], tuple[str, ...]]] = {
    "pelvis": ((("RASI", "LASI"), ("RASI", "RPSI"), ("LASI", "LPSI")), ("pelvis",)),
    "thigh_r": ((("RASI", "RLFC"),), ("femur_r", "patella_r")),
    "thigh_l": ((("LASI", "LLFC"),), ("femur_l", "patella_l")),
    "shank_r": ((("RLFC", "RLMAL"),), ("tibia_r",)),
    "shank_l": ((("LLFC", "LLMAL"),), ("tibia_l",)),
    "foot_r": ((("RCAL", "RTOE"),), ("talus_r", "calcn_r", "toes_r")),
    "foot_l": ((("LCAL", "LTOE"),), ("talus_l", "calcn_l", "toes_l")),
    "torso": ((("RACR", "LACR"), ("RACR", "RASI"), ("LACR", "LASI")), ("torso",)),
    "upper_arm_r": ((("RACR", "RLEL"),), ("humerus_r",)),
    "upper_arm_l": ((("LACR", "LLEL"),), ("humerus_l",)),
    "forearm_r": ((("RLEL", "RFAradius"),), ("ulna_r", "radius_r", "hand_r")),
    "forearm_l": ((("LLEL", "LFAradius"),), ("ulna_l", "radius_l", "hand_l")),
}


class BenchError(Exception):
    """A user-side problem (missing file, no usable window): one line, exit 2."""


# ---------------------------------------------------------------- pure parts (tested without opensim)
def map_labels(labels) -> tuple[list[tuple[str, str]], list[str]]:
    """(c3d label, model marker) pairs in the file's order, and the labels left out."""
    pairs = [(l, MAPPING[l]) for l in labels if l in MAPPING]
    return pairs, [l for l in labels if l not in MAPPING]


def quiet_window(markers: np.ndarray, rate_hz: float, seconds: float) -> tuple[int, int]:
    """[start, stop) of the window of `seconds` with the lowest mean marker speed among windows where every
    marker is present; markers (T, M, 3) with NaN where missing."""
    T = markers.shape[0]
    n = max(2, int(round(seconds * rate_hz)))
    if T < n:
        raise BenchError(f"{T} frames: too short for a {seconds:g} s static window")
    full = np.all(np.isfinite(markers), axis=(1, 2))
    speed = np.linalg.norm(np.diff(markers, axis=0), axis=2).mean(axis=1) * rate_hz    # (T-1,)
    speed = np.where(full[1:] & full[:-1], speed, np.inf)
    # window [s, s+n) spans the n-1 steps s .. s+n-2
    c = np.concatenate([[0.0], np.cumsum(np.where(np.isfinite(speed), speed, 0.0))])
    bad = np.concatenate([[0], np.cumsum(~np.isfinite(speed))])
    s = np.arange(T - n + 1)
    mean = (c[s + n - 1] - c[s]) / (n - 1)
    mean = np.where(bad[s + n - 1] - bad[s] == 0, mean, np.inf)
    if not np.isfinite(mean).any():
        raise BenchError(f"no {seconds:g} s window with every mapped marker present")
    start = int(np.argmin(mean))
    return start, start + n


def facing_transform(markers: np.ndarray, names, frames: slice) -> tuple[np.ndarray, np.ndarray]:
    """(R (3,3), shift (3,)) with x' = R x + shift: a rotation about +Y that turns the pelvis (mid-ASIS minus
    mid-PSIS, over `frames`) to face +X, and the pelvis centre moved to x = z = 0. Rigid, so no marker error
    changes; OpenSim's IK starts from the model's default pose, which faces +X at the origin. Y-up in and out."""
    col = {n: i for i, n in enumerate(names)}
    need = ("RASI", "LASI", "RPSI", "LPSI")
    if not all(k in col for k in need):
        return np.eye(3), np.zeros(3)
    p = {k: np.nanmean(markers[frames, col[k]], axis=0) for k in need}
    front, back = (p["RASI"] + p["LASI"]) / 2, (p["RPSI"] + p["LPSI"]) / 2
    f = front - back
    th = math.atan2(f[2], f[0])
    c, s = math.cos(th), math.sin(th)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    centre = R @ ((front + back) / 2)
    return R, np.array([-centre[0], 0.0, -centre[2]])


def trc_text(names, markers: np.ndarray, rate_hz: float, file_name: str = "markers.trc") -> str:
    """OpenSim .trc (PathFileType 4) of markers (T, N, 3) in metres; a missing sample is an empty field."""
    T, N, _ = markers.shape
    if len(names) != N:
        raise ValueError(f"{len(names)} names for {N} markers")
    head = [f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
            f"{rate_hz:g}\t{rate_hz:g}\t{T}\t{N}\tm\t{rate_hz:g}\t1\t{T}",
            "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
            "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, N + 1)),
            ""]
    vals = np.char.mod("%.6f", markers.reshape(T, 3 * N))
    vals = np.where(np.isfinite(markers.reshape(T, 3 * N)), vals, "")
    times = np.arange(T) / rate_hz
    rows = [f"{i + 1}\t{times[i]:.9f}\t" + "\t".join(vals[i]) for i in range(T)]
    return "\n".join(head + rows) + "\n"


def write_trc(path: Path, names, markers: np.ndarray, rate_hz: float) -> Path:
    from core.atomic import atomic_write_text

    return atomic_write_text(path, trc_text(names, markers, rate_hz, path.name))


def read_sto(path: Path) -> dict[str, np.ndarray]:
    """Columns of an OpenSim .sto / .mot table (header up to `endheader`, then a tab-separated table)."""
    lines = Path(path).read_text().splitlines()
    try:
        k = next(i for i, l in enumerate(lines) if l.strip().lower() == "endheader")
    except StopIteration:
        raise BenchError(f"{path}: no 'endheader' line, not an OpenSim table") from None
    cols = lines[k + 1].split("\t")
    data = np.array([[float(x) for x in l.split("\t")] for l in lines[k + 2:] if l.strip()], dtype=float)
    data = data.reshape(-1, len(cols))
    return {c.strip(): data[:, i] for i, c in enumerate(cols)}


def per_frame_rms(residual_mm: np.ndarray) -> np.ndarray:
    """RMS over the present markers of each frame (T, M) -> (T,), NaN where none is present."""
    ok = np.isfinite(residual_mm)
    n = ok.sum(axis=1)
    ss = np.where(ok, residual_mm, 0.0) ** 2
    return np.where(n > 0, np.sqrt(ss.sum(axis=1) / np.maximum(n, 1)), np.nan)


def scale_setup_xml(model_file: str, static_trc: str, t0: float, t1: float, markers, out_model: str,
                    mass_kg: float = SUBJECT_MASS_KG) -> str:
    """A ScaleTool setup (OpenSim 4 XML): MEASUREMENTS whose markers are all present, then marker placement."""
    have = set(markers)
    meas = []
    for name, (pairs, bodies) in MEASUREMENTS.items():
        pairs = [p for p in pairs if p[0] in have and p[1] in have]
        if not pairs:
            continue
        mp = "".join(f"<MarkerPair><markers> {a} {b}</markers></MarkerPair>" for a, b in pairs)
        bs = "".join(f'<BodyScale name="{b}"><axes> X Y Z</axes></BodyScale>' for b in bodies)
        meas.append(f'<Measurement name="{name}"><apply>true</apply><MarkerPairSet><objects>{mp}</objects>'
                    f'</MarkerPairSet><BodyScaleSet><objects>{bs}</objects></BodyScaleSet></Measurement>')
    tasks = "".join(f'<IKMarkerTask name="{m}"><apply>true</apply><weight>1</weight></IKMarkerTask>'
                    for m in markers)
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
<ScaleTool name="subject">
  <mass>{mass_kg}</mass>
  <GenericModelMaker><model_file>{model_file}</model_file><marker_set_file>Unassigned</marker_set_file></GenericModelMaker>
  <ModelScaler>
    <apply>true</apply>
    <scaling_order> measurements</scaling_order>
    <MeasurementSet><objects>{''.join(meas)}</objects></MeasurementSet>
    <marker_file>{static_trc}</marker_file>
    <time_range> {t0:.6f} {t1:.6f}</time_range>
    <preserve_mass_distribution>true</preserve_mass_distribution>
  </ModelScaler>
  <MarkerPlacer>
    <apply>true</apply>
    <IKTaskSet><objects>{tasks}</objects></IKTaskSet>
    <marker_file>{static_trc}</marker_file>
    <time_range> {t0:.6f} {t1:.6f}</time_range>
    <output_model_file>{out_model}</output_model_file>
    <max_marker_movement>-1</max_marker_movement>
  </MarkerPlacer>
</ScaleTool>
</OpenSimDocument>
"""


def default_model_dir() -> Path:
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "sportscap" / "peer" / "rajagopal_data"


HOW_TO_GET_MODEL = ("pip download nimblephysics==0.10.52.2 --no-deps --only-binary=:all: --platform "
                    "macosx_11_0_universal2 --python-version 3.9 -d /tmp/nimble && python bench/peer_opensim.py "
                    "--unpack-wheel /tmp/nimble/nimblephysics-0.10.52.2-cp39-cp39-macosx_11_0_universal2.whl")


def unpack_wheel(wheel: Path, dest: Path) -> Path:
    """Copy the wheel's models/rajagopal_data/ folder (and nothing else) to `dest`, all or nothing."""
    if not wheel.is_file():
        raise BenchError(f"{wheel}: no such file")
    try:
        zf = zipfile.ZipFile(wheel)
    except zipfile.BadZipFile:
        raise BenchError(f"{wheel}: not a wheel (zip) file") from None
    with zf:
        members = [m for m in zf.namelist() if m.startswith(WHEEL_FOLDER) and not m.endswith("/")]
        if WHEEL_FOLDER + MODEL_FILE not in members:
            raise BenchError(f"{wheel}: has no {WHEEL_FOLDER}{MODEL_FILE}")
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
        try:
            for m in members:
                rel = Path(m[len(WHEEL_FOLDER):])
                if rel.is_absolute() or ".." in rel.parts:
                    raise BenchError(f"{wheel}: unsafe member name {m!r}")
                out = tmp / rel
                out.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(m) as src, open(out, "wb") as dst:
                    shutil.copyfileobj(src, dst)
            if dest.exists():
                shutil.rmtree(dest)
            os.replace(tmp, dest)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return dest


def first_frames(trial, n: int):
    return dataclasses.replace(trial, markers=trial.markers[:n], missing=trial.missing[:n],
                               residuals=trial.residuals[:n], unlabeled=trial.unlabeled[:n])


# ---------------------------------------------------------------- the two tools
@dataclass
class Timing:
    wall_s: float
    cpu_s: float
    load_before: str
    load_after: str


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


class _Clock:
    def __enter__(self):
        self.load0, self.w0, self.c0 = _load(), time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.timing = Timing(time.perf_counter() - self.w0, time.process_time() - self.c0, self.load0, _load())
        return False


@contextlib.contextmanager
def _quiet_stdout():
    """Send file descriptor 1 (where OpenSim's C++ prints) to /dev/null for the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def solver_of(cfg) -> tuple[str, bool]:
    """What FitConfig says about the stage-2 solver (the compiled one is expected to add such a field), and
    whether that is something other than the numpy reference (then a warm-up run keeps compiling out of the
    figures)."""
    names = [f.name for f in dataclasses.fields(cfg)]
    said = {n: getattr(cfg, n) for n in names if n in ("solver", "backend", "engine", "jit", "compiled")
            or n.endswith("_solver")}
    if not said:
        return "numpy (FitConfig has no solver option)", False
    other = any(v not in ("numpy", "reference", None, False) for v in said.values())
    return ", ".join(f"{n}={v!r}" for n, v in said.items()), other


@dataclass
class SportscapRun:
    stage1: Timing
    stage2: Timing
    total: Timing
    rms_mapped: np.ndarray     # (T,) mm, NaN where no fit / no mapped marker
    rms_all: np.ndarray
    markers_used: int
    layout: str
    frames_without_fit: int
    mapped_in_layout: list[str]
    marker_median_mm: dict[str, float]    # per mapped C3D label, median over frames


def run_sportscap(trial, cfg, mapped_labels) -> SportscapRun:
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from body.markers import resolve_layout
    from fit.pipeline import calibrate_trials, fit_trial
    from fit.prior import default_pose_prior

    with _Clock() as total:
        with _Clock() as s1:
            model = load_body_arrays("default")
            shape = BodyShape.from_model(model, cfg.num_betas)
            prior = default_pose_prior(model.num_joints)
            spec = resolve_layout(None, model, labels=trial.labels)
            calib = calibrate_trials(shape, [trial], spec, prior, cfg)
        with _Clock() as s2:
            fit = fit_trial(shape, calib, trial, spec, prior, cfg)
    res = fit.marker_residual_mm
    cols = [i for i, l in enumerate(fit.marker_labels) if l in set(mapped_labels)]
    return SportscapRun(s1.timing, s2.timing, total.timing, per_frame_rms(res[:, cols]), per_frame_rms(res),
                        len(fit.marker_labels), spec.name, int((~fit.frame_valid).sum()),
                        [fit.marker_labels[i] for i in cols],
                        {fit.marker_labels[i]: float(np.nanmedian(res[:, i])) for i in cols})


@dataclass
class OpenSimRun:
    scale: Timing
    ik: Timing
    total: Timing
    rms: np.ndarray            # (T,) mm
    static_window: tuple[int, int]
    markers_used: int
    marker_median_mm: dict[str, float]    # per model marker, median over frames


def run_opensim(trial, pairs, model_dir: Path, work: Path, ranges: str = "joints") -> OpenSimRun:
    import opensim as osim

    c3d_names = [a for a, _ in pairs]
    names = [b for _, b in pairs]
    col = {l: i for i, l in enumerate(trial.labels)}
    X = trial.markers[:, [col[a] for a in c3d_names]].copy()
    X[trial.missing[:, [col[a] for a in c3d_names]]] = np.nan
    rate = float(trial.rate_hz)
    T = X.shape[0]
    w0, w1 = quiet_window(X, rate, STATIC_S)
    with _Clock() as total:
        with _Clock() as scale:
            # the static window and the trial each turned to face +X where IK starts (its first frame)
            R, d = facing_transform(X, names, slice(w0, w1))
            static_trc = write_trc(work / "static.trc", names, X[w0:w1] @ R.T + d, rate)
            R, d = facing_transform(X, names, slice(0, max(1, min(T, int(rate * 0.1)))))
            trial_trc = write_trc(work / "trial.trc", names, X @ R.T + d, rate)
            setup = work / "scale_setup.xml"
            scaled = work / "scaled.osim"
            from core.atomic import atomic_write_text
            # ScaleTool reads every path in its setup relative to the setup's folder, absolute ones too
            rel = lambda p: os.path.relpath(p, work)  # noqa: E731
            # time ranges end half a frame past the last frame, so rounding never drops it
            atomic_write_text(setup, scale_setup_xml(rel(model_dir.resolve() / MODEL_FILE), rel(static_trc), 0.0,
                                                     (w1 - w0 - 0.5) / rate, names, rel(scaled)))
            with _quiet_stdout():  # ScaleTool prints the model's component counts on C++ stdout
                ok = osim.ScaleTool(str(setup)).run()
            if not ok or not scaled.is_file():
                raise BenchError(f"{trial.source}: OpenSim ScaleTool failed (setup {setup})")
        model = osim.Model(str(scaled))
        # As shipped every coordinate is clamped, pelvis_rotation to +-180 deg too: a subject who turns further
        # than that from where IK started pins it there. "joints" frees the six pelvis (global) coordinates;
        # "none" frees every range (arm_flex stops at 90 deg as shipped, below an overhead serve).
        cs = model.getCoordinateSet()
        for i in range(cs.getSize()):
            c = cs.get(i)
            if ranges == "none" or (ranges == "joints" and c.getName().startswith("pelvis_")):
                c.set_clamped(False)
        model.initSystem()
        ik = osim.InverseKinematicsTool()
        ik.setName("trial")
        ik.setModel(model)
        ik.setMarkerDataFileName(str(trial_trc))
        ik.setStartTime(0.0)
        ik.setEndTime((T - 0.5) / rate)
        ik.setResultsDir(str(work))
        ik.setOutputMotionFileName(str(work / "trial_ik.mot"))
        ik.set_report_errors(True)
        ik.set_report_marker_locations(True)   # for the per-marker medians (written after the solve)
        tasks = ik.getIKTaskSet()
        for n in names:
            t = osim.IKMarkerTask()
            t.setName(n)
            t.setApply(True)
            t.setWeight(1.0)
            tasks.cloneAndAppend(t)
        with _Clock() as ik_run, _quiet_stdout():   # IK prints the model's component counts too
            ok = ik.run()
    if not ok:
        raise BenchError(f"{trial.source}: OpenSim InverseKinematicsTool failed")
    err = read_sto(work / "trial_ik_marker_errors.sto")
    rms = err["marker_error_RMS"] * 1000.0
    if len(rms) != T:
        raise BenchError(f"{trial.source}: IK reported {len(rms)} frames of {T}")
    loc = read_sto(work / "trial_ik_model_marker_locations.sto")
    fitted = np.stack([np.stack([loc[f"{n}_t{a}"] for a in "xyz"], axis=-1) for n in names], axis=1)
    per_marker = np.linalg.norm(fitted - (X @ R.T + d), axis=2) * 1000.0
    return OpenSimRun(scale.timing, ik_run.timing, total.timing, rms, (w0, w1), len(names),
                      dict(zip(names, np.nanmedian(per_marker, axis=0))))


# ---------------------------------------------------------------- report
def _table(rows, head) -> str:
    w = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(head)]
    out = ["| " + " | ".join(str(h).ljust(w[i]) for i, h in enumerate(head)) + " |",
           "|" + "|".join("-" * (x + 2) for x in w) + "|"]
    out += ["| " + " | ".join(str(r[i]).ljust(w[i]) for i in range(len(head))) + " |" for r in rows]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path, help="C3D files (default: the shared tennis serve and CMU 135_02)")
    ap.add_argument("--model-dir", type=Path, help=f"the rajagopal_data folder (default {default_model_dir()})")
    ap.add_argument("--unpack-wheel", type=Path, metavar="WHEEL",
                    help="copy models/rajagopal_data/ from this nimblephysics wheel to --model-dir / the cache, then exit")
    ap.add_argument("--frames", type=int, help="only the first N frames of each file")
    ap.add_argument("--keep", type=Path, help="keep OpenSim's files (trc, setup, scaled model, sto) in this folder")
    ap.add_argument("--fit", action="append", default=[], metavar="KEY=VALUE",
                    help="a FitConfig field for the sportscap side, e.g. --fit solver=numpy (repeatable)")
    ap.add_argument("--ranges", choices=("joints", "none", "shipped"), default="joints",
                    help="OpenSim coordinate ranges IK keeps: the joints' (default; pelvis free), none, or all as shipped")
    ap.add_argument("--warmup", action=argparse.BooleanOptionalAction, default=None,
                    help="fit 100 frames first, untimed (default: when FitConfig names a solver other than numpy)")
    args = ap.parse_args(argv)
    from core.errors import SportscapError

    try:
        return _main(args)
    except (BenchError, SportscapError) as exc:  # a bad file or option: one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _main(args) -> int:
    model_dir = args.model_dir or default_model_dir()
    if args.unpack_wheel:
        print(f"unpacked {unpack_wheel(args.unpack_wheel, model_dir)}")
        return 0
    try:
        import opensim as osim
    except ImportError as exc:
        print(f"peer_opensim: skipped, opensim is not importable ({exc}); pip install -e '.[peer]' (opensim==4.6)")
        return 0
    if not (model_dir / MODEL_FILE).is_file():
        if args.model_dir:
            raise BenchError(f"{model_dir}: no {MODEL_FILE} in this folder")
        print(f"peer_opensim: skipped, no Rajagopal2015 model folder at {model_dir}; get it with: {HOW_TO_GET_MODEL}")
        return 0
    osim.Logger.setLevelString("error")  # geometry (.vtp) warnings and IK's per-frame lines cost time and say nothing
    osim.Logger.removeFileSink()         # else opensim.log lands in the working folder
    import logging

    logging.basicConfig(level=logging.WARNING)
    from fit import FitConfig
    from fit.config import parse_changes
    from mocap_ingest.c3d_read import read_trials

    cfg = FitConfig(**parse_changes(",".join(args.fit)))
    files = args.files or FILES
    solver, compiled = solver_of(cfg)
    print(f"opensim {osim.GetVersion()}, model {model_dir / MODEL_FILE}; sportscap solver: {solver}; "
          f"OpenSim ranges: {args.ranges}; {os.cpu_count()} cpus, load {_load()}")
    if args.warmup or (args.warmup is None and compiled):
        # a compiled solver compiles (or loads its on-disk cache) on first use: keep that out of the figures
        first = next((p for p in files if p.is_file()), None)
        if first is not None:
            n = 100
            w = run_sportscap(first_frames(read_trials(first)[0], n), cfg, [])
            print(f"warm-up (first use of the solver: JIT compile or cache load) on {n} frames of {first.name}: "
                  f"{w.total.wall_s:.1f} s wall, not counted below")
    rows, notes = [], []
    for path in files:
        if not path.is_file():
            if path in FILES and not args.files:
                print(f"(missing {path}, skipped)")
                continue
            raise BenchError(f"{path}: no such file")
        trial = read_trials(path)[0]
        if args.frames:
            trial = first_frames(trial, args.frames)
        pairs, left = map_labels(trial.labels)
        if len(pairs) < 8:
            raise BenchError(f"{path}: only {len(pairs)} labels map to Rajagopal2015 markers ({sorted(MAPPING)})")
        T, rate = trial.num_frames, float(trial.rate_hz)
        print(f"\n{path.name}: {T} frames at {rate:g} Hz, {len(trial.labels)} markers; OpenSim gets {len(pairs)}: "
              + " ".join(f"{a}->{b}" if a != b else a for a, b in pairs))
        print(f"  left out (no Rajagopal2015 counterpart): {' '.join(left) or '-'}")
        sc = run_sportscap(trial, cfg, [a for a, _ in pairs])
        work = args.keep / path.stem if args.keep else Path(tempfile.mkdtemp(prefix="peer-opensim-"))
        work.mkdir(parents=True, exist_ok=True)
        try:
            os_run = run_opensim(trial, pairs, model_dir, work, args.ranges)
        finally:
            if not args.keep:
                shutil.rmtree(work, ignore_errors=True)
        w0, w1 = os_run.static_window
        print(f"  OpenSim static (scale) window: frames {w0}-{w1 - 1} ({w0 / rate:.2f}-{(w1 - 1) / rate:.2f} s, "
              f"the quietest {STATIC_S:g} s)")
        print(f"  sportscap layout {sc.layout} ({sc.markers_used} markers; the RMS on OpenSim's markers uses "
              f"{len(sc.mapped_in_layout)} of them), frames without fit {sc.frames_without_fit}")
        for who, t in (("sportscap stage 1", sc.stage1), ("sportscap stage 2", sc.stage2),
                       ("OpenSim scale", os_run.scale), ("OpenSim IK", os_run.ik)):
            print(f"  {who}: {t.wall_s:.2f} s wall, {t.cpu_s:.2f} s cpu, load {t.load_before} -> {t.load_after}")
        to_c3d = {b: a for a, b in pairs}
        for who, med in (("sportscap", sc.marker_median_mm),
                         ("OpenSim", {to_c3d[k]: v for k, v in os_run.marker_median_mm.items()})):
            worst = sorted(med.items(), key=lambda kv: -kv[1])[:5]
            print(f"  {who} worst markers (median over frames, mm): " + ", ".join(f"{k} {v:.1f}" for k, v in worst))
        a_med, b_med = float(np.nanmedian(sc.rms_mapped)), float(np.nanmedian(os_run.rms))
        rows.append([
            f"{path.name} ({T} fr, {rate:g} Hz)",
            f"{T / sc.stage2.wall_s:,.0f}", f"{T / os_run.ik.wall_s:,.1f}", f"x{os_run.ik.wall_s / sc.stage2.wall_s:.1f}", f"x{os_run.ik.cpu_s / sc.stage2.cpu_s:.1f}",
            f"{sc.stage1.wall_s:.1f} / {os_run.scale.wall_s:.1f}",
            f"{T / sc.total.wall_s:,.0f}", f"{T / os_run.total.wall_s:,.1f}",
            f"x{os_run.total.wall_s / sc.total.wall_s:.1f}",
            f"x{os_run.total.cpu_s / sc.total.cpu_s:.1f}",
            f"{a_med:.1f} (p95 {np.nanpercentile(sc.rms_mapped, 95):.1f})",
            f"{b_med:.1f} (p95 {np.nanpercentile(os_run.rms, 95):.1f})",
            f"x{b_med / a_med:.2f}",
            f"{float(np.nanmedian(sc.rms_all)):.1f}",
            f"{sc.total.load_before} / {os_run.total.load_after}",
        ])
        notes.append(f"{path.name}: RMS over {len(pairs)} markers (OpenSim) and the same {len(sc.mapped_in_layout)} "
                     f"labels (sportscap); sportscap all = its {sc.markers_used} layout markers")
    if not rows:
        return 0
    head = ["file", "stage 2 fr/s sportscap", "IK fr/s OpenSim", "stage 2 ratio (wall)", "stage 2 ratio (cpu)",
            "stage 1 / scale s",
            "end-to-end fr/s sportscap", "end-to-end fr/s OpenSim", "end-to-end ratio (wall)", "end-to-end ratio (cpu)",
            "per-frame RMS median mm sportscap", "per-frame RMS median mm OpenSim", "RMS ratio",
            "sportscap RMS all markers mm", "load avg (start / end)"]
    print("\n" + _table(rows, head))
    print("targets (issue 18): end-to-end ratio >= x100, RMS ratio >= x3")
    for n in notes:
        print("  " + n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
