"""Build a prior: pose sequences -> bins -> per-bin and general PCA spaces -> evaluation -> PriorArtifact.

Passes over the data (each vectorized per trial, memory bounded by one trial's frames):
1. rotation representations only: per space, the quaternion mean of every joint (the continuity reference,
   from every REFERENCE_STRIDE-th frame);
2. per space and athlete (or trial, `split_by`), streaming moments of the (continuous) feature vectors;
3. evaluation: the held-out athletes' (trials') frames (at most `eval_max_frames` per space, evenly strided).
The published spaces are fit on all athletes; the evaluation spaces on the training athletes (trials) only.
"""
from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import asdict, dataclass, field

import numpy as np

from body.arrays import SMPLArrays
from core.errors import UserInputError
from core.timestamps import utc_now
from core.version import __version__
from priors.artifact import PriorArtifact, Subspace, check_name, parse_semver
from priors.bins import BinningConfig, BinningReport, bin_sequences, split_held_out
from priors.errors import PriorError
from priors.evaluate import evaluate_spaces
from priors.pca import DEFAULT_VARIANCE, Moments, StreamingPCA
from priors.representations import (DEFAULT_VIEWS, JointModel, Representation, get_representation,
                                    poses_to_features)
from priors.continuity import ContinuityCandidates, accumulate_quat_scatter, mean_rotvec_from_scatter
from priors.sources import PoseSequence
from priors.taxonomy import GENERAL, Taxonomy

log = logging.getLogger(__name__)


SPLIT_BY = ("athlete", "trial")


@dataclass(frozen=True)
class BuildConfig:
    """What to build. variance: share of the total variance K must explain (ignored when n_components is set)."""

    name: str
    version: str
    representation: str = "smpl_body"
    variance: float | None = DEFAULT_VARIANCE
    n_components: int | None = None
    binning: BinningConfig = BinningConfig()
    held_out: tuple[str, ...] | None = None   # athlete names (or trial ids with split_by="trial")
    held_out_fraction: float = 0.25
    split_by: str = "athlete"  # "athlete" or "trial" (one athlete: hold out repetitions instead)
    views: tuple[float, ...] = DEFAULT_VIEWS
    parent_version: str = ""
    eval_max_frames: int = 5000
    min_frames: int = 10  # a bin with fewer kept frames gets no space (listed in the report)

    def validate(self) -> "BuildConfig":
        check_name(self.name)
        parse_semver(self.version)
        if self.parent_version:
            parse_semver(self.parent_version)
        get_representation(self.representation)
        if self.split_by not in SPLIT_BY:
            raise UserInputError(f"--split-by must be one of {', '.join(SPLIT_BY)}, got {self.split_by!r}")
        if self.n_components is None and (self.variance is None or not 0.0 < self.variance <= 1.0):
            raise UserInputError(f"--variance must lie in (0, 1], got {self.variance}")
        return self


@dataclass
class BuildResult:
    artifact: PriorArtifact
    binning: BinningReport
    skipped: dict[str, str] = field(default_factory=dict)


def _group_keys(binned, split_by: str) -> list[str]:
    """Per binned sequence, the unit held out together: its athlete, or its trial (session/trial where
    trial ids repeat across sessions). A trial's mirrored copy shares its key, so it never leaks across."""
    if split_by == "athlete":
        return [b.athlete for b in binned]
    pairs = {(b.seq.session_id, b.seq.trial_id) for b in binned}
    unique = len({t for _, t in pairs}) == len(pairs)
    return [b.seq.trial_id if unique else f"{b.seq.session_id}/{b.seq.trial_id}" for b in binned]


def _rows_per_frame(rep: Representation, views) -> int:
    return len(views) if rep.name == "joints2d" else 1


REFERENCE_STRIDE = 4  # the continuity anchor is a mean rotation; every 4th kept frame estimates it well


def _references(binned, rep, taxonomy) -> dict[str, np.ndarray | None]:
    """Per space: (J_rep, 3) quaternion mean rotation of each joint (rotation reps), else None."""
    keys = list(taxonomy.submotions) + [GENERAL]
    if not rep.is_rotation:
        return {k: None for k in keys}
    nj = len(rep.joint_names)
    acc = {k: np.zeros((nj, 4, 4)) for k in keys}
    for b in binned:
        every = slice(None, None, REFERENCE_STRIDE)
        poses = b.poses()[every, rep.joint_slice]
        labels = b.labels[every]
        acc[GENERAL] += accumulate_quat_scatter(poses)
        for idx in np.unique(labels):
            acc[taxonomy.submotions[idx]] += accumulate_quat_scatter(poses[labels == idx])
    return {k: (mean_rotvec_from_scatter(v) if np.trace(v[0]) > 0 else None) for k, v in acc.items()}


def build_prior(sequences: list[PoseSequence], taxonomy: Taxonomy, config: BuildConfig,
                body_model: SMPLArrays | None = None, *, created_utc: str | None = None) -> BuildResult:
    """Build the artifact (not written; see `priors.artifact.write_artifact` and `Registry.publish`).

    BLAS is pinned to one thread meanwhile: the work is many small (frames-of-one-trial x D) products, for
    which thread start-up costs more than it gains (17x slower on a loaded 2-core machine).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _build(sequences, taxonomy, config, body_model, created_utc)


def _build(sequences, taxonomy, config, body_model, created_utc) -> BuildResult:
    config.validate()
    rep = get_representation(config.representation)
    digests = sorted({s.body_model_digest for s in sequences if s.body_model_digest})
    if len(digests) > 1:
        raise PriorError(f"the fits use {len(digests)} different body models ({', '.join(d[:12] for d in digests)}); "
                         "a prior is built for one", hint="select fits of one body model")
    jm = JointModel(body_model) if body_model is not None else None
    if digests and jm is not None and digests[0] != jm.digest:
        raise PriorError(f"the fits were made with body model {digests[0][:12]}, not the given "
                         f"{body_model.model_id} ({jm.digest[:12]})", hint="pass the body model the fitter used")
    bm_digest = digests[0] if digests else (jm.digest if jm else "")
    assumed_model = not digests and jm is not None  # e.g. AMASS .npz fits record no body model digest
    bm_id = next((s.body_model_id for s in sequences if s.body_model_id), "") or (body_model.model_id if body_model else "")
    if not rep.is_rotation and jm is None:
        raise PriorError(f"representation {rep.name} needs the body model", hint="pass --body-model")

    binned, breport = bin_sequences(sequences, taxonomy, config.binning)
    groups = _group_keys(binned, config.split_by)
    train, held = split_held_out(groups, config.held_out, config.held_out_fraction, what=config.split_by)
    refs = _references(binned, rep, taxonomy)
    rows = _rows_per_frame(rep, config.views)

    # pass 2: moments per (space, group)
    moments: dict[tuple[str, str], Moments] = defaultdict(lambda: Moments.zeros(rep.dim))
    for b, g in zip(binned, groups):
        poses = b.poses()
        labels = np.repeat(b.labels, rows)
        if rep.is_rotation:  # both representatives once per trial, then one choice per space
            cand = ContinuityCandidates(poses[:, rep.joint_slice])
            moments[(GENERAL, g)].add(cand.choose(refs[GENERAL]).reshape(len(poses), -1))
            for idx in np.unique(b.labels):
                m = taxonomy.submotions[idx]
                sel = b.labels == idx
                moments[(m, g)].add(cand.choose(refs[m], sel).reshape(int(sel.sum()), -1))
        else:
            X = poses_to_features(poses, rep, joint_model=jm, views=config.views)
            moments[(GENERAL, g)].add(X)
            for idx in np.unique(b.labels):
                moments[(taxonomy.submotions[idx], g)].add(X[labels == idx])

    def merged(space: str, members) -> Moments:
        out = Moments.zeros(rep.dim)
        for a in members:
            if (space, a) in moments:
                out.merge(moments[(space, a)])
        return out

    spaces: dict[str, Subspace] = {}
    train_pca: dict[str, StreamingPCA] = {}
    skipped: dict[str, str] = {}
    all_groups = tuple(sorted(set(train) | set(held)))
    for key in list(taxonomy.submotions) + [GENERAL]:
        mo = merged(key, all_groups)
        if mo.n < max(config.min_frames, 2):
            skipped[key] = f"{mo.n} frames (< {max(config.min_frames, 2)})"
            continue
        pca = StreamingPCA(n_components=config.n_components, variance=config.variance).fit_moments(mo)
        if not pca.total_variance_ > 0:  # every frame the same pose (e.g. failed fits): nothing to embed
            skipped[key] = f"zero variance: all {mo.n} frames are the same pose"
            continue
        spaces[key] = Subspace(
            name=key, mean=pca.mean_, components=pca.components_, eigenvalues=pca.explained_variance_,
            weights=pca.weights_, eigenvalue_kind="variance", total_variance=pca.total_variance_,
            n_frames=pca.n_samples_seen_, cumulative_ratio=pca.cumulative_variance_ratio_,
            reference=refs[key],
            variance_threshold=float(config.variance) if config.n_components is None else float("nan"))
        tr = merged(key, train)
        if held and tr.n >= max(config.min_frames, 2):
            train_pca[key] = StreamingPCA(n_components=rep.dim, variance=None).fit_moments(tr)
    if GENERAL not in spaces:
        if skipped.get(GENERAL, "").startswith("zero variance"):
            raise PriorError(f"nothing to build: {skipped[GENERAL]} ({breport.frames_per_bin})",
                             hint="check the fits (all-zero or constant poses come from failed fits)")
        raise PriorError(f"too few frames to build any space ({breport.frames_per_bin})")

    held_set = set(held)
    held_binned = [b for b, g in zip(binned, groups) if g in held_set]
    evaluation = evaluate_spaces(held_binned, taxonomy, rep, train_pca, spaces, refs, jm, config) if held else {
        "skipped": f"fewer than two {config.split_by}s: no held-out evaluation"
                   + (" (one athlete: --split-by trial holds out trials instead)"
                      if config.split_by == "athlete" and len({b.seq.trial_id for b in binned}) >= 2 else "")}
    evaluation.update({"split_by": config.split_by, "train": list(train), "held_out": list(held)})
    if config.split_by == "athlete":  # the keys schema-2 artifacts have always carried
        evaluation.update({"train_athletes": list(train), "held_out_athletes": list(held)})

    sources = tuple({"session_id": s.session_id, "trial_id": s.trial_id, "fit_id": s.fit_id,
                     "content_hash": s.content_hash, "athlete": s.athlete, "frames": s.num_frames,
                     "rate_hz": s.rate_hz} for s in sequences)
    fitter_configs = [s.fitter_config for s in sequences if s.fitter_config]
    fitter_config = fitter_configs[0] if fitter_configs and all(c == fitter_configs[0] for c in fitter_configs) \
        else {"per_fit": fitter_configs} if fitter_configs else {}
    build_config = {k: v for k, v in asdict(config).items() if k not in ("name", "version")}
    build_config["binning_report"] = breport.to_dict()
    build_config["skipped_spaces"] = skipped
    art = PriorArtifact(
        name=config.name, version=config.version, representation=rep.name, units=rep.units, spaces=spaces,
        body_model_id=bm_id, body_model_digest=bm_digest, joint_names=rep.joint_names,
        taxonomy_name=taxonomy.name, taxonomy_version=taxonomy.version, sources=sources,
        fitter_config=fitter_config, build_config=build_config, evaluation=evaluation,
        notes="Spaces are fit on all athletes; the evaluation on the training athletes, tested on the held-out "
              "ones. Rotations are made continuous against each space's reference before PCA."
              + (f" The fits record no body model; {bm_id} ({bm_digest[:12]}), the model given to the build, is "
                 "recorded as theirs." if assumed_model else ""),
        origin="build", code_version=__version__, created_utc=created_utc or utc_now(),
        parent_version=config.parent_version)
    return BuildResult(art, breport, skipped)


__all__ = ["BuildConfig", "BuildResult", "build_prior"]
