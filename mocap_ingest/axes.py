"""Lab axis conventions: the rotation that takes a lab frame with a given up axis to the project's Y-up frame.

Axes are written as a signed letter ("+Z", "-Y", "Z" = "+Z"). The rotation is proper (det +1), so a
right-handed lab frame stays right-handed; the horizontal axes follow the usual Vicon -> SMPL convention
(Z-up lab: x stays x, lab z becomes y, lab y becomes -z).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from core.errors import UserInputError
from mocap_ingest.trial import Trial

__all__ = ["AXES", "UNIT_TO_M", "AxisEvidence", "SessionAxis", "axis_evidence", "detect_up_axis", "lab_to_y_up",
           "in_session_frame", "parse_axis", "session_up_axis", "trial_axis_evidence", "y_up_to_lab"]

AXES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

# R such that v_project = R @ v_lab, for each lab up axis.
_R = {
    "+Y": np.eye(3),
    "-Y": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),
    "+Z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "-Z": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "+X": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),
    "-X": np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], float),
}

# POINT:UNITS as found (lower-cased, stripped) -> metres per unit.
UNIT_TO_M = {"mm": 1e-3, "millimeters": 1e-3, "millimetres": 1e-3, "cm": 1e-2, "m": 1.0, "meters": 1.0, "metres": 1.0}


def parse_axis(axis: str) -> str:
    """Normalize 'z', 'Z', '+z' -> '+Z'; UserInputError for anything else."""
    text = str(axis).strip().upper()
    if len(text) == 1:
        text = "+" + text
    if text not in _R:
        raise UserInputError(f"unknown up axis {axis!r}", hint="use one of X, Y, Z with an optional sign, e.g. +Z")
    return text


def lab_to_y_up(up_axis: str) -> np.ndarray:
    """(3, 3) rotation taking lab coordinates with `up_axis` up to project coordinates (Y up)."""
    return _R[parse_axis(up_axis)].copy()


def y_up_to_lab(up_axis: str) -> np.ndarray:
    """(3, 3) rotation taking project coordinates (Y up) to a lab frame with `up_axis` up."""
    return _R[parse_axis(up_axis)].T.copy()


# Canonical labels that sit high (head, neck) and low (feet) on a standing body: the gravity cue when known.
# Vendor spellings included (Motion Analysis THEA, Xsens pTopOfHead, Shadow Head/LeftFoot, BTS "r heel", ART LFOO).
_HIGH = frozenset({"LFHD", "RFHD", "LBHD", "RBHD", "C7", "HEAD", "HEADEND", "THEA", "FHEA", "RHEA", "LHEA",
                   "TOPHEAD", "PTOPOFHEAD", "PC7SPINALPROCESS", "CV7"})
_LOW = frozenset({"LHEE", "RHEE", "LTOE", "RTOE", "LANK", "RANK", "LMT5", "RMT5", "LMT1", "RMT1", "LTO", "RTO",
                  "PLEFTHEELFOOT", "PRIGHTHEELFOOT", "PLEFTTOE", "PRIGHTTOE", "LEFTFOOT", "RIGHTFOOT", "LEFTTOE",
                  "RIGHTTOE", "LEFTHEEL", "RIGHTHEEL", "LHEEL", "RHEEL", "LMET", "RMET", "LFOO", "RFOO",
                  "LFCC", "RFCC", "LFM1", "RFM1", "LFM5", "RFM5"})


# What counts as an upright frame: the head-foot vector long (an extended body, not a tuck), within
# _ALIGN_DEG of a lab axis, turning slower than _MAX_TURN_RAD_S and the body moving slower than _MAX_SPEED_M_S
# (a somersault turns at 10+ rad/s; standing sway and walking stay well under 1 rad/s and 2 m/s).
_ALIGN_DEG = 25.0
_MAX_TURN_RAD_S = 1.0
_MAX_SPEED_M_S = 2.0
_EXTENDED = 0.75             # of the trial's 95th-percentile head-foot distance
_MIN_UPRIGHT_S = 0.1         # less than this of upright frames is no evidence
_MIN_SHARE = 0.6             # the winning axis needs this share of the upright time
_MAX_FRAMES = 4000           # frames looked at per trial (evenly spread); enough for the axis
_FLOOR_TOL_M = 0.1           # spread (p90 - p10) of the upright frames' lowest point along a steady floor


@dataclass(frozen=True)
class AxisEvidence:
    """What one trial's markers say about the lab's up axis (in the lab frame, before any rotation).

    votes: signed axis -> seconds of upright frames whose head-minus-foot vector points along it.
    fallback: (axis, how) from whole-trial statistics, for trials without any upright frame.
    """

    votes: dict[str, float]
    seconds: float
    fallback: tuple[str, str] | None = None
    floor: dict[str, float] = field(default_factory=dict)

    @property
    def upright_s(self) -> float:
        return float(sum(self.votes.values()))

    @property
    def axis(self) -> str | None:
        """The axis the upright frames agree on, or None when they are too few or split.

        When they are split (a stand and a lie, a stand and a handstand), the axis along which every one
        of those frames rests on one floor wins: a body lying in a pit or standing on its hands has its
        lowest point where the standing feet were along the true up axis only."""
        if self.upright_s < _MIN_UPRIGHT_S:
            return None
        cands = sorted(a for a, v in self.votes.items() if v >= _MIN_UPRIGHT_S)
        steady = [a for a in cands if self.floor.get(a, np.inf) <= _FLOOR_TOL_M]
        if len(cands) > 1 and len(steady) == 1:
            return steady[0]
        best = max(sorted(self.votes), key=lambda a: self.votes[a])
        return best if self.votes[best] >= _MIN_SHARE * self.upright_s else None

    @property
    def how(self) -> str:
        if self.axis is not None:
            split = len([v for v in self.votes.values() if v >= _MIN_UPRIGHT_S]) > 1
            return (f"head above feet in {self.votes[self.axis]:.1f} s of upright frames"
                    + (", the one axis with a steady floor" if split else ""))
        return self.fallback[1] if self.fallback else "no usable marker data"

    def guess(self) -> tuple[str, str] | None:
        """(axis, how) this trial alone would give: its upright frames, else the whole-trial fallback."""
        if self.axis is not None:
            return self.axis, self.how
        return self.fallback

    def to_json(self) -> dict[str, Any]:
        return {"votes": {k: round(v, 4) for k, v in sorted(self.votes.items())}, "seconds": round(self.seconds, 4),
                "fallback": list(self.fallback) if self.fallback else None,
                "floor": {k: round(v, 4) for k, v in sorted(self.floor.items())}}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> AxisEvidence:
        fb = d.get("fallback")
        return cls({str(k): float(v) for k, v in d.get("votes", {}).items()}, float(d.get("seconds", 0.0)),
                   (str(fb[0]), str(fb[1])) if fb else None,
                   {str(k): float(v) for k, v in (d.get("floor") or {}).items()})

    @staticmethod
    def pooled(items: Sequence[AxisEvidence]) -> AxisEvidence:
        """The evidence of several subjects' trials of one file (or several files) together."""
        votes: dict[str, float] = {}
        floor: dict[str, float] = {}
        for e in items:
            for k, v in e.votes.items():
                votes[k] = votes.get(k, 0.0) + v
            for k, v in e.floor.items():   # each trial has its own floor: the worst spread of them
                floor[k] = max(floor.get(k, 0.0), v)
        fb = next((e.fallback for e in items if e.fallback), None)
        return AxisEvidence(votes, float(sum(e.seconds for e in items)), fb, floor)


def axis_evidence(points: np.ndarray, labels: Sequence[str], rate_hz: float | None = None, *,
                  hint: str | None = None) -> AxisEvidence:
    """Upright-frame evidence of one trial: points (T, K, 3) metres in the lab frame, NaN where missing;
    labels: K canonical labels; rate_hz: frame rate (None: 100 Hz assumed, the thresholds are loose).

    Only frames where the body is upright count: head markers and foot markers at nearly full standing
    distance, along one lab axis, the body neither turning nor travelling fast. A somersault, a tuck or a
    dive's flight never qualify, so a trial that turns through every direction cannot outvote the frames
    where the athlete stands. The whole-trial heuristics are kept as `fallback`.
    """
    pts = np.asarray(points, dtype=np.float64)
    rate = float(rate_hz) if rate_hz and np.isfinite(rate_hz) and rate_hz > 0 else 100.0
    T = pts.shape[0] if pts.ndim == 3 else 0
    labels = list(labels)
    hi = [i for i, x in enumerate(labels) if x in _HIGH]
    lo = [i for i, x in enumerate(labels) if x in _LOW]
    votes: dict[str, float] = {}
    fallback = _whole_trial_axis(pts, labels, hint=hint) if pts.size else None
    if not (hi and lo and T >= 3):
        return AxisEvidence(votes, T / rate, fallback)
    step = max(1, int(np.ceil(T / _MAX_FRAMES)))
    sel = pts[::step]
    dt = step / rate
    with np.errstate(invalid="ignore"), _quiet():
        head = np.nanmean(sel[:, hi], axis=1)
        foot = np.nanmean(sel[:, lo], axis=1)
    d = head - foot                                      # (N, 3)
    length = np.linalg.norm(d, axis=1)
    ok = np.isfinite(length) & (length > 0)
    if ok.sum() < 3:
        return AxisEvidence(votes, T / rate, fallback)
    u = np.where(ok[:, None], d / np.where(ok, length, 1.0)[:, None], np.nan)
    centre = 0.5 * (head + foot)
    k = max(1, int(round(0.05 / dt)))                    # +-50 ms
    N = d.shape[0]
    turn = np.full(N, np.inf)
    speed = np.full(N, np.inf)
    if N > 2 * k:
        cos = np.clip(np.einsum("ij,ij->i", u[:-2 * k], u[2 * k:]), -1.0, 1.0)
        turn[k:N - k] = np.arccos(cos) / (2 * k * dt)
        speed[k:N - k] = np.linalg.norm(centre[2 * k:] - centre[:-2 * k], axis=1) / (2 * k * dt)
    with np.errstate(invalid="ignore"):
        ref = float(np.nanpercentile(length[ok], 95))
        comp = np.abs(np.nan_to_num(u))
        axis_k = np.argmax(comp, axis=1)
        aligned = comp[np.arange(N), axis_k] >= np.cos(np.radians(_ALIGN_DEG))
        upright = ok & aligned & (length >= _EXTENDED * ref) & (turn < _MAX_TURN_RAD_S) & (speed < _MAX_SPEED_M_S)
    floor: dict[str, float] = {}
    if upright.any():
        signs = u[np.flatnonzero(upright), axis_k[upright]] < 0
        codes = axis_k[upright] * 2 + signs.astype(int)
        counts = np.bincount(codes, minlength=6)
        with np.errstate(invalid="ignore"), _quiet():
            low = np.nanmin(sel[upright], axis=1)      # (n, 3) lowest point of each upright frame, per axis
            high = np.nanmax(sel[upright], axis=1)
        for c in np.flatnonzero(counts):
            name = ("-" if c % 2 else "+") + "XYZ"[c // 2]
            votes[name] = float(counts[c] * dt)
            rest = high[:, c // 2] if c % 2 else low[:, c // 2]   # along -X the lowest point is the largest x
            rest = rest[np.isfinite(rest)]
            if rest.size:
                floor[name] = float(np.percentile(rest, 90) - np.percentile(rest, 10))
    return AxisEvidence(votes, T / rate, fallback, floor)


def detect_up_axis(points: np.ndarray, labels: tuple[str, ...] | list[str], *, hint: str | None = None,
                   rate_hz: float | None = None) -> tuple[str, str]:
    """Guess the lab's up axis from one trial's markers; returns (axis like '+Z', how it was found, in words).

    points: (T, K, 3) float, metres, lab frame, NaN where missing. labels: K canonical labels.
    1. The frames where the body is upright (`axis_evidence`): the axis their head - foot vectors share.
    2. Otherwise the whole-trial statistics (`_whole_trial_axis`).
    One trial is weak evidence (a dive, a roll); a session decides its axis over all its trials
    (`session_up_axis`).
    """
    ev = axis_evidence(points, labels, rate_hz, hint=hint)
    return ev.guess() or _default_axis(hint)


def _default_axis(hint: str | None) -> tuple[str, str]:
    try:
        return parse_axis(hint), "POINT:Y_SCREEN (no usable marker data)"
    except Exception:
        return "+Z", "default (no usable marker data)"


@dataclass(frozen=True)
class SessionAxis:
    """The up axis of a session's lab, how it was decided (in words), and from which trials.

    source: given (session.toml / --up-axis) | static | joint | fallback | default.
    """

    axis: str
    how: str
    trials: tuple[str, ...] = ()
    source: str = "given"

    def to_json(self) -> dict[str, Any]:
        return {"axis": self.axis, "how": self.how, "source": self.source, "trials": list(self.trials)}


def trial_axis_evidence(trial: Trial) -> AxisEvidence:
    """`axis_evidence` of a parsed trial, taken back to its lab frame (the trial is stored Y up)."""
    lab = trial.markers @ lab_to_y_up(trial.up_axis_found)   # v_lab = R^T v_project, on row vectors
    return axis_evidence(lab, trial.labels, trial.rate_hz)


def in_session_frame(trial: Trial, session: SessionAxis) -> Trial:
    """A trial read in its lab frame (up axis given as '+Y': no rotation) turned into the project frame of
    the session's up axis: the same numbers the reader gives when told the axis, and the conversion and
    the method recorded with the session's reason."""
    if trial.up_axis_found != "+Y":
        raise ValueError(f"trial is already rotated ({trial.up_axis_found}-up)")
    R = lab_to_y_up(session.axis)
    conversions = [c for c in trial.conversions if "-up -> +Y-up" not in c]
    if session.axis != "+Y":
        conversions.append(f"{session.axis}-up -> +Y-up (session: {session.how})")
    meta = {**trial.meta, "up_axis_method": f"session: {session.how}"}
    return replace(trial, markers=trial.markers @ R.T, unlabeled=trial.unlabeled @ R.T, up_axis_found=session.axis,
                   conversions=tuple(conversions), meta=meta)


def session_up_axis(items: Sequence[tuple[str, str, AxisEvidence]]) -> SessionAxis:
    """Decide one up axis for a session from its trials' evidence: items are (trial name, kind, evidence).
    (An axis the session states, in session.toml or with --up-axis, is not decided: it wins.)

    1. The static/calibration trials' upright frames, when any has them (a standing body).
    2. Otherwise all trials jointly: each trial with upright frames votes for its axis; the axis most
       trials agree on wins (ties: the most upright seconds). A roll or a dive seen alone can point the
       wrong way; a lab has one frame, so the other trials outvote it.
    3. No upright frame anywhere: the whole-trial guesses, by the same majority.
    """
    items = list(items)
    statics = [(n, e) for n, kind, e in items if kind == "static" and e.axis is not None]
    if statics:
        pooled = AxisEvidence.pooled([e for _, e in statics])
        if pooled.axis is not None:
            names = tuple(n for n, _ in statics)
            return SessionAxis(pooled.axis, f"static trial{'s' if len(names) > 1 else ''} {', '.join(names)}: "
                                            f"head above feet in {pooled.votes[pooled.axis]:.1f} s of upright frames",
                               names, source="static")
    plural = "s" if len(items) > 1 else ""
    # each trial votes once: its upright frames' axis (weight: their seconds, for ties)
    tally: dict[str, list[tuple[str, float]]] = {}
    for n, _, e in items:
        if e.axis is not None:
            tally.setdefault(e.axis, []).append((n, e.votes[e.axis]))
    if tally:
        best = max(sorted(tally), key=lambda a: (len(tally[a]), sum(s for _, s in tally[a])))
        names = tuple(n for n, _ in tally[best])
        secs = sum(s for _, s in tally[best])
        return SessionAxis(best, f"jointly over {len(items)} trial{plural}: the upright frames of {len(names)} of "
                                 f"{sum(len(v) for v in tally.values())} agree (head above feet in {secs:.1f} s)", names,
                           source="joint")
    guesses: dict[str, list[tuple[str, float, str]]] = {}
    for n, _, e in items:
        if e.fallback is not None:
            guesses.setdefault(e.fallback[0], []).append((n, e.seconds, e.fallback[1]))
    if guesses:
        best = max(sorted(guesses), key=lambda a: (len(guesses[a]), sum(s for _, s, _ in guesses[a])))
        names = tuple(n for n, _, _ in guesses[best])
        return SessionAxis(best, f"jointly over {len(items)} trial{plural} without upright frames: {len(names)} of "
                                 f"{sum(len(v) for v in guesses.values())} agree ({guesses[best][0][2]})", names,
                           source="fallback")
    return SessionAxis("+Z", "default (no usable marker data)", source="default")


def _whole_trial_axis(points: np.ndarray, labels: tuple[str, ...] | list[str], *, hint: str | None = None) -> tuple[str, str]:
    """The up axis from a whole trial's statistics (when no frame shows an upright body); (axis, how).

    points: (T, K, 3) float, any unit, lab frame, NaN where missing. labels: K canonical labels.
    1. Head markers above foot markers (when the labels say which is which): the axis of the mean
       head - foot vector, with its sign.
    2. Otherwise the axis of largest per-frame body extent (a body is taller than it is wide, whatever
       it travels); when no axis stands out (seated, lying, rolling), the axis of the file's view hint
       (POINT:Y_SCREEN), else the axis along which the lowest marker stays steadiest (floor contact).
       The sign: where the body sits (lab origins are on the floor, so the body is on the + side), else
       the hint's sign (unreliable on its own: Qualisys writes -Z for Z-up labs).
    Falls back to `hint`, then '+Z' (the most common lab convention) when there is no data at all.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[0] > 120:  # the axis does not need every frame; nan-percentiles per frame are slow
        pts = pts[np.linspace(0, pts.shape[0] - 1, 120).round().astype(int)]
    labels = list(labels)
    hi = [i for i, x in enumerate(labels) if x in _HIGH]
    lo = [i for i, x in enumerate(labels) if x in _LOW]
    if hi and lo and pts.size:
        with np.errstate(invalid="ignore"), _quiet():
            diff = np.nanmean(pts[:, hi], axis=1) - np.nanmean(pts[:, lo], axis=1)  # (T, 3)
            d = np.nanmedian(diff, axis=0)
        if np.isfinite(d).all() and np.linalg.norm(d) > 0:
            k = int(np.argmax(np.abs(d)))
            if abs(d[k]) > 0.7 * np.linalg.norm(d):
                return ("+" if d[k] > 0 else "-") + "XYZ"[k], "head markers above foot markers"
    hint_axis = None
    if hint:
        try:
            hint_axis = parse_axis(hint)
        except Exception:  # a malformed hint in the file is no reason to fail
            hint_axis = None
    finite = np.isfinite(pts).all(axis=-1)
    if pts.size and finite.sum() >= 3:
        with np.errstate(invalid="ignore"), _quiet():
            ext = np.nanpercentile(pts, 95, axis=1) - np.nanpercentile(pts, 5, axis=1)  # (T, 3)
            ext = np.nanmedian(ext, axis=0)
            centre = np.nanmedian(pts.reshape(-1, 3), axis=0)
            low = np.nanmin(pts, axis=1)  # (T, 3) lowest marker per frame along each axis
            span = np.nanmax(pts.reshape(-1, 3), axis=0) - np.nanmin(pts.reshape(-1, 3), axis=0)
            floor = (np.nanpercentile(low, 90, axis=0) - np.nanpercentile(low, 10, axis=0)) / np.maximum(span, 1e-12)
        if np.isfinite(ext).all() and ext.max() > 0:
            order = np.argsort(ext)[::-1]
            if ext[order[0]] >= 1.3 * ext[order[1]]:
                k, how = int(order[0]), "largest per-frame body extent"
            elif hint_axis is not None:
                # no axis stands out (seated, lying): the capture software's view axis is the better guess
                k, how = "XYZ".index(hint_axis[1]), "POINT:Y_SCREEN (body extent ambiguous)"
            elif np.isfinite(floor).all():
                # lying, rolling or sitting: the body's lowest point stays on the floor while it moves
                k, how = int(np.argmin(floor)), "steadiest lowest point (floor contact)"
            else:
                k, how = int(order[0]), "largest per-frame body extent (ambiguous)"
            if abs(centre[k]) > 0.05 * max(ext[k], 1e-12):
                # lab origins sit on the floor, so the body is on the + side of the up axis
                return ("+" if centre[k] > 0 else "-") + "XYZ"[k], how
            if hint_axis is not None and "XYZ".index(hint_axis[1]) == k:
                return hint_axis, how + ", sign from POINT:Y_SCREEN"
            return "+" + "XYZ"[k], how
    if hint_axis is not None:
        return hint_axis, "POINT:Y_SCREEN (no usable marker data)"
    return "+Z", "default (no usable marker data)"


class _quiet:
    """Silence numpy's all-NaN-slice RuntimeWarnings inside a block (they are expected for gaps)."""

    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)
