"""Simulated fits for tests, benchmarks and demos: sub-motion clusters with low-dimensional structure.

Each sub-motion m has a mean pose a^m and a few orthonormal directions B^m (`latent_dim`, with decreasing
spread); a frame is a^m + z B^m + athlete offset + isotropic noise. So a per-bin PCA needs about
`latent_dim` components while the general space needs about (number of bins) x latent_dim. The root
somersaults through +-pi to exercise the continuity fix.
"""
from __future__ import annotations

import numpy as np

from mocap_ingest.annotation import Interval
from mocap_ingest.trial import Event
from priors.sources import PoseSequence, make_sequence


def make_synthetic_sequences(submotions: tuple[str, ...] = ("take-off", "somersault", "twist", "entry"), *,
                             n_athletes: int = 6, trials_per_athlete: int = 3, frames_per_segment: int = 60,
                             latent_dim: int = 3, noise: float = 0.01, seed: int = 0,
                             labels_from: str = "intervals", rate_hz: float = 120.0,
                             body_model_digest: str = "") -> list[PoseSequence]:
    """Trials that visit every sub-motion in order, `frames_per_segment` frames each.

    labels_from: "intervals" (annotation), "events" (one event per sub-motion start) or "trial" (each trial
    is one sub-motion, cycling through them). Poses: (T, 24, 3) radians.
    """
    rng = np.random.default_rng(seed)
    D = 69
    means = rng.normal(0.0, 0.12, (len(submotions), D))
    bases = []
    for _ in submotions:
        q, _ = np.linalg.qr(rng.normal(size=(D, latent_dim)))
        bases.append(q.T * np.linspace(0.5, 0.2, latent_dim)[:, None])
    athletes = [f"A{i:02d}" for i in range(n_athletes)]
    offsets = {a: rng.normal(0.0, 0.01, D) for a in athletes}
    out = []
    for a in athletes:
        for t in range(trials_per_athlete):
            order = list(range(len(submotions))) if labels_from != "trial" else [t % len(submotions)]
            body, intervals, events = [], [], []
            for idx in order:
                z = rng.normal(size=(frames_per_segment, latent_dim))
                z[:, 0] = np.sin(np.linspace(0, 2 * np.pi, frames_per_segment)) * 1.5  # smooth motion
                seg = means[idx] + z @ bases[idx] + offsets[a] + rng.normal(0.0, noise, (frames_per_segment, D))
                start = sum(len(b) for b in body)
                intervals.append(Interval(start, start + frames_per_segment - 1, submotions[idx]))
                events.append(Event(submotions[idx].title(), "General", start, start / rate_hz))
                body.append(seg)
            body = np.concatenate(body)
            T = len(body)
            angle = np.linspace(-0.9 * np.pi, 2.9 * np.pi, T)  # somersault: crosses +-pi
            root = np.stack([np.zeros(T), np.zeros(T), np.zeros(T)], axis=1)
            root[:, 0] = (angle + np.pi) % (2 * np.pi) - np.pi
            poses = np.concatenate([root, body], axis=1).reshape(T, 24, 3)
            kw = dict(body_model_digest=body_model_digest)
            if labels_from == "intervals":
                kw["intervals"] = tuple(intervals)
            elif labels_from == "events":
                kw["events"] = tuple(events)
            else:
                kw["trial_label"] = submotions[order[0]]
            out.append(make_sequence(poses, athlete=a, trial_id=f"{a}_t{t}", session_id=f"S{a}",
                                     rate_hz=rate_hz, **kw))
    return out


def write_example_fits(folder, *, n_athletes: int = 6, trials_per_athlete: int = 3, frames_per_segment: int = 60,
                       seed: int = 0):
    """Write `make_synthetic_sequences` as AMASS-style fits: <folder>/<athlete>/<trial>.npz (poses (T, 72),
    trans, betas, mocap_framerate) plus <trial>.labels.json annotations. Returns the written .npz paths."""
    import io
    import json
    from pathlib import Path

    from core.atomic import atomic_write_bytes, atomic_write_text

    folder = Path(folder)
    paths = []
    for s in make_synthetic_sequences(n_athletes=n_athletes, trials_per_athlete=trials_per_athlete,
                                      frames_per_segment=frames_per_segment, seed=seed):
        buf = io.BytesIO()
        np.savez(buf, poses=s.poses.reshape(s.num_frames, 72), trans=np.zeros((s.num_frames, 3)),
                 betas=np.asarray(s.betas), mocap_framerate=np.float64(s.rate_hz), gender="neutral",
                 surface_model_type="smpl")
        path = folder / s.athlete / f"{s.trial_id}.npz"
        atomic_write_bytes(path, buf.getvalue())
        atomic_write_text(path.with_name(f"{s.trial_id}.labels.json"), json.dumps(
            [{"start": iv.start, "end": iv.end, "label": iv.label} for iv in s.intervals], indent=1) + "\n")
        paths.append(path)
    return paths


__all__ = ["make_synthetic_sequences", "write_example_fits"]
