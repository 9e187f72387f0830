"""Sub-motion bins: per-frame labels from three sources, the quality gate, stride, mirroring, athlete split.

Label precedence (first that applies wins, per trial): an annotation file (`PoseSequence.intervals`) >
C3D events (`PoseSequence.events`) > one label for the whole trial (`PoseSequence.trial_label`, else the
build's `default_label`). Frames no source labels are left out and counted as `unlabeled`.

Events map to intervals by the taxonomy's event rule (docs/taxonomy-format.md), walked in frame order:
- an event a rule lists under `open` starts that sub-motion; otherwise an event whose label names a
  sub-motion (alias resolved) starts it, unless the taxonomy lists it as that sub-motion's own `close`;
- a sub-motion runs until the next event that starts one, or the next `close` event (any rule's: sub-motions
  never overlap), after which frames are unlabeled until the next start; the last one runs to the trial end;
- at one frame, a close comes before a start (intervals are half-open: [open, close));
- other events (Foot Strike, ...) are ignored and counted (`FrameLabels.ignored_events`).
A taxonomy without rules keeps the name rule alone.
"""
from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from core.errors import UserInputError
from mocap_ingest.errors import AnnotationError
from priors.errors import PriorError
from body.mirror import mirror_rotvecs
from priors.sources import PoseSequence
from priors.taxonomy import Taxonomy, normalize_submotion

UNLABELED = -1


@dataclass(frozen=True)
class FrameLabels:
    """labels: (T,) int16 index into `taxonomy.submotions`, -1 where no source labels the frame.
    ignored_events: labels of the trial's events that neither open nor close a sub-motion."""

    labels: np.ndarray
    source: str  # "annotation" | "events" | "trial" | "none"
    ignored_events: tuple[str, ...] = ()


def label_frames(seq: PoseSequence, taxonomy: Taxonomy, default_label: str | None = None) -> FrameLabels:
    """Per-frame sub-motion labels of one trial, by the precedence in the module docstring."""
    T = seq.num_frames
    labels = np.full(T, UNLABELED, dtype=np.int16)
    where = f"trial {seq.trial_id}"
    if seq.intervals is not None:
        names = taxonomy.require([iv.label for iv in seq.intervals], where + " annotation")
        for iv, name in zip(seq.intervals, names):
            if iv.end >= T:
                raise AnnotationError(f"{where}: interval {iv.start}..{iv.end} ({iv.label}) runs past the last "
                                      f"frame {T - 1}")
            labels[iv.start:iv.end + 1] = taxonomy.index(name)
        return FrameLabels(labels, "annotation")
    boundaries, ignored = _event_boundaries(seq, taxonomy)
    if boundaries:
        for (frame, idx), nxt in zip(boundaries, boundaries[1:] + [(T, None)]):
            labels[max(frame, 0):max(nxt[0], 0)] = idx
        return FrameLabels(labels, "events", ignored)
    label = seq.trial_label if seq.trial_label is not None else default_label
    if label is not None:
        labels[:] = taxonomy.index(taxonomy.require([label], where + " trial label")[0])
        return FrameLabels(labels, "trial", ignored)
    return FrameLabels(labels, "none", ignored)


def _event_boundaries(seq: PoseSequence, taxonomy: Taxonomy) -> tuple[list[tuple[int, int]], tuple[str, ...]]:
    """(frame, label index or -1) boundaries from the trial's events, by the rule in the module docstring,
    in frame order (a close before a start at the same frame); and the labels of the events ignored."""
    rules = taxonomy.event_rules()
    opens = {ev: lab for lab, rule in rules.items() for ev in rule.open}
    closes: dict[str, set[str]] = {}
    for lab, rule in rules.items():
        for ev in rule.close:
            closes.setdefault(ev, set()).add(lab)
    out, ignored = [], []
    for ev in seq.events:
        if ev.frame >= seq.num_frames:
            continue
        name = normalize_submotion(ev.label)
        opened = opens.get(name)
        if opened is None:
            resolved = taxonomy.resolve(name)
            if resolved is not None and resolved not in closes.get(name, ()):
                opened = resolved
        if opened is not None:
            out.append((ev.frame, taxonomy.index(opened)))
        elif name in closes:
            out.append((ev.frame, UNLABELED))
        else:
            ignored.append(ev.label)
    out.sort(key=lambda b: (b[0], b[1] != UNLABELED))  # stable: same-frame starts keep their file order
    return out, tuple(ignored)


@dataclass(frozen=True)
class GateConfig:
    """Frames pass when valid, finite, residual <= max_residual_mm and outlier_frac <= max_outlier_frac.

    Unknown (NaN) residuals and outlier fractions pass: they are absent information, not bad fits.
    """

    max_residual_mm: float = 30.0
    max_outlier_frac: float = 0.25


def quality_gate(seq: PoseSequence, gate: GateConfig) -> tuple[np.ndarray, dict[str, int]]:
    """(T,) bool keep-mask and the count of frames each reason removed (a frame counts once, first reason)."""
    nan = ~np.all(np.isfinite(seq.poses.reshape(seq.num_frames, -1)), axis=1)
    invalid = ~seq.valid.astype(bool) & ~nan
    with np.errstate(invalid="ignore"):
        resid = (seq.residual_mm > gate.max_residual_mm) & ~nan & ~invalid
        outl = (seq.outlier_frac > gate.max_outlier_frac) & ~nan & ~invalid & ~resid
    keep = ~(nan | invalid | resid | outl)
    return keep, {"nan": int(nan.sum()), "invalid": int(invalid.sum()), "residual": int(resid.sum()),
                  "outliers": int(outl.sum())}


@dataclass(frozen=True)
class BinningConfig:
    """stride: keep frames t with t % stride == 0 (120 Hz neighbours are near duplicates); mirror: also add
    every kept frame mirrored left/right (augmentation); default_label: whole-trial label of last resort."""

    gate: GateConfig = GateConfig()
    stride: int = 1
    mirror: bool = False
    default_label: str | None = None

    def __post_init__(self) -> None:
        if int(self.stride) < 1:
            raise UserInputError(f"--stride must be >= 1, got {self.stride}")


@dataclass(frozen=True, eq=False)
class BinnedSequence:
    """The kept frames of one trial (or of its mirror image). frames: (N,) indices; labels: (N,) int16."""

    seq: PoseSequence
    frames: np.ndarray
    labels: np.ndarray
    mirrored: bool = False

    @property
    def athlete(self) -> str:
        return self.seq.athlete

    def poses(self) -> np.ndarray:
        """(N, 24, 3) float64 radians of the kept frames (mirrored when `mirrored`)."""
        p = self.seq.poses[self.frames]
        return mirror_rotvecs(p) if self.mirrored else p


@dataclass
class BinningReport:
    """What binning kept and dropped. frames_per_bin counts kept frames (mirrored copies included)."""

    total_frames: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: {"nan": 0, "invalid": 0, "residual": 0,
                                                             "outliers": 0, "unlabeled": 0, "stride": 0})
    label_sources: dict[str, int] = field(default_factory=dict)
    frames_per_bin: dict[str, int] = field(default_factory=dict)
    mirrored: bool = False
    ignored_events: dict[str, int] = field(default_factory=dict)  # label -> count, in event-labelled trials

    def to_dict(self) -> dict:
        return {"total_frames": self.total_frames, "dropped": dict(self.dropped),
                "label_sources": dict(self.label_sources), "frames_per_bin": dict(self.frames_per_bin),
                "mirrored": self.mirrored, "ignored_events": dict(self.ignored_events)}


def bin_sequences(sequences: list[PoseSequence], taxonomy: Taxonomy,
                  config: BinningConfig = BinningConfig()) -> tuple[list[BinnedSequence], BinningReport]:
    """Label, gate and stride every trial; returns the kept frames per trial (plus mirrors) and a report."""
    if not sequences:
        raise PriorError("no pose sequences to build from")
    if config.default_label is not None:
        taxonomy.require([config.default_label], "--default-label")
    report = BinningReport(mirrored=config.mirror)
    sources: Counter = Counter()
    ignored: Counter = Counter()
    per_bin = np.zeros(len(taxonomy.submotions), dtype=np.int64)
    out: list[BinnedSequence] = []
    for seq in sequences:
        fl = label_frames(seq, taxonomy, config.default_label)
        sources[fl.source] += 1
        if fl.source == "events":
            ignored.update(fl.ignored_events)
        keep, counts = quality_gate(seq, config.gate)
        for k, v in counts.items():
            report.dropped[k] += v
        unlabeled = keep & (fl.labels == UNLABELED)
        report.dropped["unlabeled"] += int(unlabeled.sum())
        keep &= ~unlabeled
        on_stride = (np.arange(seq.num_frames) % int(config.stride)) == 0
        report.dropped["stride"] += int((keep & ~on_stride).sum())
        keep &= on_stride
        report.total_frames += seq.num_frames
        frames = np.flatnonzero(keep)
        if frames.size == 0:
            continue
        labels = fl.labels[frames]
        per_bin += np.bincount(labels, minlength=len(per_bin)) * (2 if config.mirror else 1)
        out.append(BinnedSequence(seq, frames, labels))
        if config.mirror:
            out.append(BinnedSequence(seq, frames, labels, mirrored=True))
    report.label_sources = dict(sorted(sources.items()))
    report.ignored_events = dict(sorted(ignored.items()))
    report.frames_per_bin = {m: int(n) for m, n in zip(taxonomy.submotions, per_bin)}
    if not out:
        raise PriorError(f"no frame passed the quality gate and labeling ({report.dropped})",
                         hint="check the sub-motion labels (annotation files, events, --default-label) and thresholds")
    return out, report


def split_held_out(groups, held_out: tuple[str, ...] | None = None, fraction: float = 0.25, *,
                   what: str = "athlete") -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(train groups, held-out groups); a group is an athlete (or a trial, `what` names which in messages).
    Explicit `held_out` wins; otherwise a deterministic choice of round(fraction * n) groups (at least 1 when
    there are >= 2), ranked by sha256 of the name so the split does not depend on input order. With one group
    nothing is held out."""
    names = sorted(set(groups))
    if held_out is not None:
        missing = sorted(set(held_out) - set(names))
        if missing:
            listed = ", ".join(names[:12]) + (f" and {len(names) - 12} more" if len(names) > 12 else "")
            raise UserInputError(f"held-out {what}(s) {', '.join(missing)} not in the data ({what}s: {listed})")
        held = tuple(sorted(set(held_out)))
    else:
        if not 0.0 <= fraction < 1.0:
            raise UserInputError(f"held-out fraction must lie in [0, 1), got {fraction}")
        n = 0 if len(names) < 2 or fraction == 0 else max(1, int(round(fraction * len(names))))
        n = min(n, len(names) - 1) if names else 0
        ranked = sorted(names, key=lambda a: hashlib.sha256(a.encode()).hexdigest())
        held = tuple(sorted(ranked[:n]))
    train = tuple(a for a in names if a not in held)
    return train, held


__all__ = [
    "UNLABELED",
    "FrameLabels",
    "label_frames",
    "GateConfig",
    "quality_gate",
    "BinningConfig",
    "BinnedSequence",
    "BinningReport",
    "bin_sequences",
    "split_held_out",
]
