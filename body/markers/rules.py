"""Anatomical placement rules: where each standard marker sits on any SMPL-like body mesh.

A rule never names a vertex id. It works on the model's rest mesh at beta = 0 (zero pose = T-pose, palms
down; metres, Y up, +Z forward, +X = the body's left), its 24 SMPL joints (J_regressor @ v_template) and
its skinning weights, so the same rule places the marker on the default Anny-derived model, on official
SMPL topology or on any other SMPL-format model.

Every rule is a ray cast: start at `origin`, a weighted sum of joints (and the pseudo-joint `head_top`,
the highest vertex skinned to the head) plus an offset in metres scaled by body height / 1.70 m; go along
`direction`; among the vertices whose dominant skinning joint is in `segments` and that lie within a few
millimetres of the ray (the radius grows until some are found), take the one farthest along the ray: the
skin point where the ray leaves the body. So "LKNE: ray from left_knee toward +X" reads "the most lateral
skin point at the knee joint's height and depth", i.e. the lateral femoral epicondyle.

Rules are written for the left side (or the midline); right-side rules are their mirror images (x -> -x,
left_* <-> right_*). RBAK (Plug-in Gait's asymmetry marker on the right scapula) has no left twin.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from body.arrays import SMPL_JOINT_NAMES, SMPLArrays
from body.mirror import mirror_joint_name
from core.errors import SportscapError

__all__ = ["BODY_PARTS", "MARKER_SETS", "MarkerRule", "RuleError", "place_markers", "rules_for", "unconstrained_parts"]

REFERENCE_HEIGHT_M = 1.70
MAX_REACH_M = 0.35  # a ray never reaches farther than this from its origin (keeps it on its segment)


class RuleError(SportscapError):
    """A placement rule found no skin vertex on this model (the mesh is not SMPL-like there)."""


@dataclass(frozen=True)
class MarkerRule:
    """One marker's placement rule (see the module docstring). Joint names are SMPL joint names."""

    label: str
    anatomy: str                                   # the landmark, in words
    origin: tuple[tuple[str, float], ...]          # weighted joints (weights sum to 1)
    direction: tuple[float, float, float]          # ray direction, body frame (normalized on use)
    segments: tuple[str, ...]                      # dominant skinning joint of eligible vertices
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)   # metres at 1.70 m body height
    skin_offset_m: float | None = None             # marker centre to skin; None = the layout default

    def mirrored(self, label: str) -> "MarkerRule":
        """The right-side twin: x negated, left_* and right_* swapped."""
        return MarkerRule(
            label=label,
            anatomy=self.anatomy.replace("left", "right"),
            origin=tuple((mirror_joint_name(n), w) for n, w in self.origin),
            direction=(-self.direction[0], self.direction[1], self.direction[2]),
            segments=tuple(mirror_joint_name(s) for s in self.segments),
            offset=(-self.offset[0], self.offset[1], self.offset[2]),
            skin_offset_m=self.skin_offset_m,
        )

    def describe(self) -> str:
        """The rule in one line, as written into layout files."""
        terms = " + ".join(f"{w:g}*{n}" for n, w in self.origin)
        off = "" if not any(self.offset) else " + (%g, %g, %g) m*height/1.70" % self.offset
        d = np.asarray(self.direction, dtype=float)
        d = d / np.linalg.norm(d)
        return (f"{self.anatomy}: outermost skin point on the ray from {terms}{off} along "
                f"({d[0]:.2f}, {d[1]:.2f}, {d[2]:.2f}); skin of {', '.join(self.segments)}")


def _r(label, anatomy, origin, direction, segments, offset=(0.0, 0.0, 0.0), skin=None) -> MarkerRule:
    return MarkerRule(label, anatomy, tuple(origin), tuple(direction), tuple(segments), tuple(offset), skin)


WRIST_BAR_M = 0.02  # wrist-bar markers sit ~2 cm off the styloids (measured 9.3 cm WRA-WRB on real data)


# Left-side / midline rules, Plug-in Gait names (canonical labels). Directions in the T-pose frame:
# the arm's lateral side faces up (+Y), the thumb side forward (+Z), the back of the hand up.
_HEAD = ("head",)
_BASE: dict[str, MarkerRule] = {r.label: r for r in [
    _r("LFHD", "left front head, over the left temple", [("head", 0.55), ("head_top", 0.45)],
       (0.82, 0.0, 0.57), _HEAD),
    _r("LBHD", "left back head, on the occiput", [("head", 0.6), ("head_top", 0.4)],
       (0.6, 0.0, -0.8), _HEAD),
    _r("C7", "spinous process of the 7th cervical vertebra", [("neck", 1.0)], (0.0, 0.0, -1.0),
       ("neck", "spine3", "left_collar", "right_collar")),
    _r("T10", "spinous process of the 10th thoracic vertebra", [("spine3", 0.85), ("spine2", 0.15)],
       (0.0, 0.0, -1.0), ("spine3", "spine2", "spine1")),
    _r("CLAV", "jugular notch of the sternum", [("left_collar", 0.5), ("right_collar", 0.5)],
       (0.0, 0.0, 1.0), ("spine3", "neck", "left_collar", "right_collar")),
    _r("STRN", "xiphoid process of the sternum", [("spine3", 0.7), ("spine2", 0.3)], (0.0, 0.0, 1.0),
       ("spine3", "spine2", "spine1")),
    _r("LSHO", "left acromio-clavicular joint (top of the shoulder, towards the back)",
       [("left_collar", 0.15), ("left_shoulder", 0.85)], (0.0, 1.0, -0.3), ("left_collar", "left_shoulder")),
    _r("LUPA", "left upper arm, postero-lateral, between shoulder and elbow",
       [("left_shoulder", 0.5), ("left_elbow", 0.5)], (0.0, 0.7, -0.7), ("left_shoulder", "left_elbow")),
    _r("LELB", "left lateral humeral epicondyle", [("left_elbow", 1.0)], (0.0, 1.0, 0.0),
       ("left_elbow", "left_shoulder")),
    _r("LFRM", "left forearm, dorso-ulnar, between elbow and wrist", [("left_elbow", 0.5), ("left_wrist", 0.5)],
       (0.0, 1.0, -0.2), ("left_elbow", "left_wrist")),
    _r("LWRA", "left radial styloid (thumb side of the wrist bar)", [("left_wrist", 0.6), ("left_hand", 0.4)], (0.0, 0.0, 1.0),
       ("left_wrist", "left_elbow", "left_hand"), skin=WRIST_BAR_M),
    _r("LWRB", "left ulnar styloid (little-finger side of the wrist bar)", [("left_wrist", 0.6), ("left_hand", 0.4)],
       (0.0, 0.0, -1.0), ("left_wrist", "left_elbow", "left_hand"), skin=WRIST_BAR_M),
    _r("LFIN", "back of the left hand below the 2nd-3rd knuckles", [("left_wrist", -0.2), ("left_hand", 1.2)],
       (0.0, 1.0, 0.0), ("left_hand", "left_wrist")),
    _r("LASI", "left anterior superior iliac spine", [("left_hip", 1.0)], (0.0, 0.0, 1.0),
       ("pelvis", "left_hip", "spine1"), offset=(0.03, 0.07, 0.0)),
    _r("LPSI", "left posterior superior iliac spine", [("left_hip", 0.5), ("pelvis", 0.5)], (0.0, 0.0, -1.0),
       ("pelvis", "spine1", "left_hip"), offset=(0.0, 0.075, 0.0)),
    _r("LTHI", "left thigh, lateral, mid thigh", [("left_hip", 0.5), ("left_knee", 0.5)], (1.0, 0.0, 0.0),
       ("left_hip", "left_knee")),
    _r("LKNE", "left lateral femoral epicondyle", [("left_knee", 1.0)], (1.0, 0.0, 0.0),
       ("left_knee", "left_hip")),
    _r("LTIB", "left shank, lateral, upper half", [("left_knee", 0.58), ("left_ankle", 0.42)], (1.0, 0.0, 0.0),
       ("left_knee", "left_ankle")),
    _r("LSHN", "left shin (CMU): antero-lateral shank, upper half", [("left_knee", 0.6), ("left_ankle", 0.4)],
       (1.0, 0.0, 0.3), ("left_knee", "left_ankle")),
    _r("LANK", "left lateral malleolus", [("left_ankle", 1.0)], (1.0, 0.0, 0.0), ("left_ankle", "left_knee"),
       offset=(0.0, 0.03, -0.005)),
    _r("LHEE", "left calcaneus, posterior, at the height of the toe marker", [("left_ankle", 1.0)],
       (0.0, -0.2, -1.0), ("left_ankle", "left_foot"), offset=(0.0, -0.015, 0.0)),
    _r("LTOE", "left 2nd metatarsal head, dorsum of the forefoot", [("left_foot", 1.0)], (0.0, 1.0, 0.0),
       ("left_foot", "left_ankle"), offset=(-0.01, 0.0, -0.01)),
    _r("LMT5", "left 5th metatarsal, lateral edge of the foot", [("left_ankle", 0.4), ("left_foot", 0.6)],
       (1.0, 0.0, 0.0), ("left_foot", "left_ankle")),
    _r("RBAK", "right scapula (Plug-in Gait's asymmetry marker)", [("spine3", 0.35), ("right_shoulder", 0.65)],
       (0.0, 0.0, -1.0), ("spine3", "spine2", "right_collar")),
    # Markers of the Helen Hayes / Cortex, Qualisys (ISB names) and Xsens MVN full-body sets that Plug-in
    # Gait has no twin for (names chosen here: canonical labels never start with L/R unless sided).
    _r("HDTOP", "top of the head (vertex; Cortex THEA, Xsens pTopOfHead)", [("head", 1.0)], (0.0, 1.0, 0.0), _HEAD),
    _r("HDFRONT", "front of the head, midline, on the forehead (Cortex FHEA)", [("head", 0.55), ("head_top", 0.45)],
       (0.0, 0.0, 1.0), _HEAD),
    _r("HDBACK", "back of the head, midline, on the occiput (Cortex RHEA, Xsens pBackOfHead)",
       [("head", 0.6), ("head_top", 0.4)], (0.0, 0.0, -1.0), _HEAD),
    _r("LEAR", "left side of the head at the ear (Xsens pLeftAuricularis)", [("head", 1.0)], (1.0, 0.0, 0.0), _HEAD),
    _r("SACR", "sacrum, midline between the posterior iliac spines (Cortex VSAC, Xsens pSacrum)", [("pelvis", 1.0)],
       (0.0, 0.0, -1.0), ("pelvis", "spine1", "left_hip", "right_hip"), offset=(0.0, 0.06, 0.0)),
    _r("LWRI", "left wrist, dorsal, between the styloids (Cortex LWRI)", [("left_wrist", 0.6), ("left_hand", 0.4)],
       (0.0, 1.0, 0.0), ("left_wrist", "left_elbow", "left_hand")),
    _r("LELBM", "left medial humeral epicondyle", [("left_elbow", 1.0)], (0.0, -1.0, 0.0),
       ("left_elbow", "left_shoulder")),
    _r("LKNEM", "left medial femoral epicondyle", [("left_knee", 1.0)], (-1.0, 0.0, 0.0), ("left_knee", "left_hip")),
    _r("LANKM", "left medial malleolus", [("left_ankle", 1.0)], (-1.0, 0.0, 0.0), ("left_ankle", "left_knee"),
       offset=(0.0, 0.03, -0.005)),
]}

_MIDLINE = {"C7", "T10", "CLAV", "STRN", "RBAK", "HDTOP", "HDFRONT", "HDBACK", "SACR"}


def _all_rules() -> dict[str, MarkerRule]:
    rules = dict(_BASE)
    for label, rule in _BASE.items():
        if label not in _MIDLINE and label.startswith("L"):
            rules["R" + label[1:]] = rule.mirrored("R" + label[1:])
    return rules


RULES: dict[str, MarkerRule] = _all_rules()

_HEAD4 = ("LFHD", "RFHD", "LBHD", "RBHD")
_TRUNK = ("C7", "T10", "CLAV", "STRN", "RBAK")
_ARMS = tuple(s + m for s in "LR" for m in ("SHO", "UPA", "ELB", "FRM", "WRA", "WRB", "FIN"))
_PELVIS = ("LASI", "RASI", "LPSI", "RPSI")
# Marker sets by canonical label (CMU's LFWT/LBWT/RBAC are aliases of LASI/LPSI/RBAK, see labels.py).
MARKER_SETS: dict[str, tuple[str, ...]] = {
    "plug-in-gait-39": _HEAD4 + _TRUNK + _ARMS + _PELVIS
    + tuple(s + m for s in "LR" for m in ("THI", "KNE", "TIB", "ANK", "HEE", "TOE")),
    "cmu-41": _HEAD4 + _TRUNK + _ARMS + _PELVIS
    + tuple(s + m for s in "LR" for m in ("THI", "KNE", "SHN", "ANK", "HEE", "TOE", "MT5")),
    # Everything above and the Helen Hayes / Cortex, Qualisys and Xsens markers Plug-in Gait lacks (medial
    # epicondyles and malleoli, single wrist marker, midline head, ears, sacrum): the layout for those files.
    "full-body-57": _HEAD4 + ("HDTOP", "HDFRONT", "HDBACK", "LEAR", "REAR") + _TRUNK + ("SACR",) + _ARMS
    + ("LWRI", "RWRI", "LELBM", "RELBM") + _PELVIS
    + tuple(s + m for s in "LR" for m in ("THI", "KNE", "KNEM", "TIB", "SHN", "ANK", "ANKM", "HEE", "TOE", "MT5")),
}

# Body parts and the markers that constrain them (a part with none of its markers is left to the prior:
# e.g. forearms without a wrist marker keep their rest pose). `unconstrained_parts` names them per trial.
BODY_PARTS: dict[str, tuple[str, ...]] = {
    "head": ("LFHD", "RFHD", "LBHD", "RBHD", "HDTOP", "HDFRONT", "HDBACK", "LEAR", "REAR"),
    "trunk": ("C7", "T10", "CLAV", "STRN", "RBAK"),
    "pelvis": ("LASI", "RASI", "LPSI", "RPSI", "SACR"),
    **{f"{side} {part}": tuple(s + m for m in marks)
       for s, side in (("L", "left"), ("R", "right"))
       for part, marks in (("upper arm", ("UPA", "ELB", "ELBM")), ("forearm", ("FRM", "WRA", "WRB", "WRI")),
                           ("hand", ("FIN",)), ("thigh", ("THI", "KNE", "KNEM")),
                           ("shank", ("TIB", "SHN", "ANK", "ANKM")), ("foot", ("HEE", "TOE", "MT5")))},
}


def unconstrained_parts(labels) -> tuple[str, ...]:
    """The body parts (BODY_PARTS order) none of whose markers is among the canonical `labels`."""
    have = set(labels)
    return tuple(part for part, marks in BODY_PARTS.items() if not have.intersection(marks))


def rules_for(marker_set: str) -> tuple[MarkerRule, ...]:
    """The rules of one marker set, in the set's label order."""
    if marker_set not in MARKER_SETS:
        from core.errors import UserInputError

        raise UserInputError(f"unknown marker set '{marker_set}'",
                             hint="choose one of: " + ", ".join(sorted(MARKER_SETS)))
    return tuple(RULES[label] for label in MARKER_SETS[marker_set])


def _points(arrays: SMPLArrays, verts: np.ndarray, dominant: np.ndarray) -> dict[str, np.ndarray]:
    """The 24 SMPL joints (the model's first 24, SMPL order) and the pseudo-joint head_top."""
    joints = np.asarray(arrays.J_regressor, dtype=np.float64)[:24] @ verts
    pts = {name: joints[i] for i, name in enumerate(SMPL_JOINT_NAMES)}
    head_v = np.flatnonzero(dominant == SMPL_JOINT_NAMES.index("head"))
    if head_v.size == 0:
        raise RuleError("no vertex is skinned mainly to the head joint; the model is not SMPL-like")
    top = verts[head_v[np.argmax(verts[head_v, 1])]]
    pts["head_top"] = np.array([pts["head"][0], top[1], pts["head"][2]])
    return pts


def place_markers(arrays: SMPLArrays, rules: tuple[MarkerRule, ...]) -> np.ndarray:
    """Vertex id (M,) int64 for each rule on this model's beta=0 rest mesh."""
    verts = np.asarray(arrays.v_template, dtype=np.float64)
    W = np.asarray(arrays.weights, dtype=np.float64)[:, :24]
    dominant = W.argmax(axis=1)
    pts = _points(arrays, verts, dominant)
    height = float(verts[:, 1].max() - verts[:, 1].min())
    scale = height / REFERENCE_HEIGHT_M
    index = {n: i for i, n in enumerate(SMPL_JOINT_NAMES)}
    out = np.empty(len(rules), dtype=np.int64)
    for m, rule in enumerate(rules):
        origin = sum(w * pts[n] for n, w in rule.origin) + scale * np.asarray(rule.offset)
        d = np.asarray(rule.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        allowed = np.isin(dominant, [index[s] for s in rule.segments])
        rel = verts - origin
        t = rel @ d
        perp = np.linalg.norm(rel - t[:, None] * d, axis=1)
        ok = allowed & (t > 0) & (t < MAX_REACH_M * scale)
        chosen = -1
        for radius in (0.006, 0.012, 0.024, 0.048, 0.096):
            cand = np.flatnonzero(ok & (perp < radius * scale))
            if cand.size:
                chosen = int(cand[np.argmax(t[cand])])
                break
        if chosen < 0:
            raise RuleError(f"marker {rule.label}: no skin vertex of {', '.join(rule.segments)} on the ray "
                            f"({rule.anatomy}); the model is not SMPL-like there")
        out[m] = chosen
    return out
