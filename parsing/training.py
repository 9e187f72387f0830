"""Train, save, load and run the action parser.

A model folder holds `parser.pt` (torch.save of tensors and plain values only, written atomically, read with
`torch.load(weights_only=True)`): the weights, the ModelConfig, the schema (name, version), the label vocabulary
(the dive numbers seen in training: the task head's classes), the prior's identity (spec, name@version, digest,
spaces) and the training history; and `training.json`, the same summary for people.
"""
from __future__ import annotations

import json
import logging
import time
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from core.atomic import atomic_path, atomic_write_text
from core.errors import newer_version_error
from parsing.data import ParseData
from parsing.errors import ModelFileError, MissingFileError, UserInputError
from parsing.features import Features, alpha_features, prior_channels
from parsing.schema import Schema, load_schema

__all__ = ["TrainConfig", "TrainResult", "ParserBundle", "train_parser", "save_parser", "load_parser", "parse",
           "evaluate", "Prediction", "MODEL_FORMAT", "MODEL_VERSION"]

log = logging.getLogger(__name__)
MODEL_FORMAT = "sportscap.parser"
MODEL_VERSION = 1
MODEL_FILE = "parser.pt"


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 30
    batch_size: int = 32
    lr: float = 3e-3
    lr_drop_at: float = 0.7          # the learning rate drops 10x after this share of the epochs (as the paper's steps)
    weight_decay: float = 1e-4
    scale_jitter: float = 0.1        # augmentation: joints and alpha scaled by U(1 -+ this) (near/far views)
    seed: int = 0
    # torch threads while training (restored after). 1: on the shared 2-core lab machine two threads made a step
    # 5x slower (4.8 s vs ~1 s for a batch, measured under load 10); None leaves torch's setting.
    threads: int | None = 1

    def validate(self) -> "TrainConfig":
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise UserInputError(f"epochs and batch size must be >= 1 and lr > 0, got {self.epochs}, "
                                 f"{self.batch_size}, {self.lr}")
        return self


@dataclass(frozen=True, eq=False)
class ParserBundle:
    """A trained parser and everything needed to run it."""

    model: object                    # parsing.model.ActionParser (eval mode)
    schema: Schema
    labels: tuple[str, ...]
    prior: dict                      # spec, name, version, digest, channels [(space, K)]
    history: list = field(default_factory=list)


@dataclass(frozen=True)
class TrainResult:
    bundle: ParserBundle
    history: list                    # per epoch: loss, train_top1, val_top1 (label), seconds
    step_seconds: float              # mean wall time per optimizer step


def _space_identity(space, spec: str) -> dict:
    return {"spec": str(spec), "name": space.name, "version": space.version, "digest": space.digest,
            "channels": [[k, int(n)] for k, n in prior_channels(space)]}


def _tensors(data: ParseData, space, labels: Sequence[str] | None):
    import torch

    alpha = alpha_features(space, data.body_poses) if space is not None else np.zeros((len(data), data.joints.shape[1], 1),
                                                                                     np.float32)
    lab_index = {l: i for i, l in enumerate(labels or ())}
    y = np.array([lab_index.get(l, -1) for l in data.label], np.int64)
    return (torch.as_tensor(data.joints), torch.as_tensor(alpha), torch.as_tensor(data.attr_index()),
            torch.as_tensor(y))


def train_parser(data: ParseData, space, model_cfg, cfg: TrainConfig = TrainConfig(), *, val: ParseData | None = None,
                 prior_spec: str = "", progress: Callable[[dict], None] | None = None) -> TrainResult:
    """Train an ActionParser on `data` (alpha from `space`, an EmbeddingSpace; None is allowed for a model
    without P-stream). `val` (held-out athletes) is scored after every epoch for the history."""
    import torch

    cfg.validate()
    threads = torch.get_num_threads()
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    try:
        return _train(data, space, model_cfg, cfg, val, prior_spec, progress)
    finally:
        torch.set_num_threads(threads)


def _recalibrate_bn(model, J, A, needs_p: bool, batch: int = 256) -> None:
    """BatchNorm statistics re-estimated over the whole training set with the final weights (the running
    averages lag weights that moved fast; a handful of dives then scores lower in eval mode than in training)."""
    import torch

    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    momenta = [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None              # cumulative average over the pass
    model.eval()
    for m in bns:
        m.train()
    with torch.no_grad():
        for s in range(0, len(J), batch):
            model(J[s:s + batch], A[s:s + batch] if needs_p else None)
    for m, mom in zip(bns, momenta):
        m.momentum = mom
    model.eval()


def _train(data, space, model_cfg, cfg, val, prior_spec, progress):
    import torch

    from parsing.model import ActionParser, parsing_loss

    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    labels = tuple(sorted(set(data.label.tolist())))
    needs_p = "P" in model_cfg.streams
    if needs_p and space is None:
        raise UserInputError("the P-stream needs a prior (--prior)")
    J, A, Y_attr, Y = _tensors(data, space if needs_p else None, labels)
    model_cfg = replace(model_cfg, alpha_dim=int(A.shape[-1]) if needs_p else 0,
                        attr_sizes=tuple(len(a.values) for a in data.schema.attributes), num_labels=len(labels),
                        frames=int(J.shape[1]))
    model = ActionParser(model_cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    drop_epoch = max(1, int(round(cfg.epochs * cfg.lr_drop_at)))
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [drop_epoch], 0.1)
    prior = _space_identity(space, prior_spec) if needs_p else {}
    bundle = ParserBundle(model, data.schema, labels, prior)
    history, step_times = [], []
    N = len(data)
    for epoch in range(cfg.epochs):
        model.train()
        t0 = time.perf_counter()
        order = rng.permutation(N)
        total, correct = 0.0, 0
        for s in range(0, N, cfg.batch_size):
            idx = torch.as_tensor(order[s:s + cfg.batch_size])
            if len(idx) < 2:      # BatchNorm needs two samples
                continue
            ts = time.perf_counter()
            scale = torch.as_tensor(rng.uniform(1 - cfg.scale_jitter, 1 + cfg.scale_jitter, (len(idx), 1, 1, 1)),
                                    dtype=torch.float32)
            out = model(J[idx] * scale, A[idx] * scale[..., 0] if needs_p else None)
            loss, _ = parsing_loss(out, Y_attr[idx], Y[idx], model_cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
            step_times.append(time.perf_counter() - ts)
            total += float(loss.detach()) * len(idx)
            correct += int((out["label"].argmax(1) == Y[idx]).sum())
        sched.step()
        if val is not None and len(val):
            _recalibrate_bn(model, J, A, needs_p)
        row = {"epoch": epoch + 1, "loss": total / N, "train_top1": correct / N,
               "seconds": time.perf_counter() - t0}
        if val is not None and len(val):
            row["val_top1"] = evaluate(bundle, val, space)["label"]
        history.append(row)
        if progress:
            progress(row)
    _recalibrate_bn(model, J, A, needs_p)
    bundle = replace(bundle, history=history)
    return TrainResult(bundle, history, float(np.mean(step_times)) if step_times else 0.0)


def _predict(bundle: ParserBundle, joints: np.ndarray, body_poses: np.ndarray, space, batch: int = 256):
    """Softmax outputs: (label probabilities (N, L), [attribute probabilities (N, n_a)] or None)."""
    import torch

    m = bundle.model
    m.eval()
    needs_p = "P" in m.cfg.streams
    alpha = alpha_features(space, body_poses) if needs_p else None
    labs, attrs = [], []
    with torch.no_grad():
        for s in range(0, len(joints), batch):
            out = m(torch.as_tensor(joints[s:s + batch]),
                    torch.as_tensor(alpha[s:s + batch]) if needs_p else None)
            labs.append(torch.softmax(out["label"], 1).numpy())
            attrs.append([torch.softmax(a, 1).numpy() for a in out["attrs"]])
    lab = np.concatenate(labs)
    if not attrs[0]:
        return lab, None
    return lab, [np.concatenate([a[i] for a in attrs]) for i in range(len(attrs[0]))]


def evaluate(bundle: ParserBundle, data: ParseData, space) -> dict[str, float]:
    """Top-1 accuracy: "label" (the task head), "label_from_attrs" (the argmax attributes assembled by the
    grammar; SAMB only) and one per attribute (a black box's attributes are its label decoded)."""
    lab, attrs = _predict(bundle, data.joints, data.body_poses, space)
    pred = np.array(bundle.labels)[lab.argmax(1)]
    out = {"label": float(np.mean(pred == data.label))}
    sch = bundle.schema
    if attrs is None:
        dec = [sch.decode(p) for p in pred]
        for a in sch.attributes:
            out[a.name] = float(np.mean([d[a.name] == t for d, t in zip(dec, data.attrs[a.name])]))
        return out
    chosen = {a.name: np.array(a.values)[attrs[i].argmax(1)] for i, a in enumerate(sch.attributes)}
    for a in sch.attributes:
        out[a.name] = float(np.mean(chosen[a.name] == data.attrs[a.name]))
    assembled = []
    for i in range(len(data)):
        try:
            assembled.append(sch.encode({n: chosen[n][i] for n in sch.names}))
        except Exception:          # an argmax combination the grammar has no number for: counts as wrong
            assembled.append("")
    out["label_from_attrs"] = float(np.mean(np.array(assembled) == data.label))
    return out


@dataclass(frozen=True)
class Prediction:
    """One parsed motion: attribute -> (value, probability) and the label from the task head with its
    probability, plus the label the grammar assembles from the most likely attributes ("" when invalid)."""

    attributes: dict[str, tuple[str, float]]
    label: str
    label_probability: float
    label_from_attributes: str
    top: list[tuple[str, float]]

    def to_dict(self) -> dict:
        return {"attributes": {k: {"value": v, "probability": round(p, 4)} for k, (v, p) in self.attributes.items()},
                "label": self.label, "label_probability": round(self.label_probability, 4),
                "label_from_attributes": self.label_from_attributes,
                "top": [{"label": l, "probability": round(p, 4)} for l, p in self.top]}


def parse(bundle: ParserBundle, feats: Features, space) -> Prediction:
    lab, attrs = _predict(bundle, feats.joints[None], feats.body_poses[None], space)
    order = np.argsort(-lab[0])
    label = bundle.labels[order[0]]
    sch = bundle.schema
    if attrs is None:   # black box: the attributes of its label, with the label's probability
        dec = sch.decode(label)
        chosen = {n: (dec[n], float(lab[0, order[0]])) for n in sch.names}
    else:
        chosen = {a.name: (a.values[int(attrs[i][0].argmax())], float(attrs[i][0].max()))
                  for i, a in enumerate(sch.attributes)}
    try:
        assembled = sch.encode({k: v for k, (v, _) in chosen.items()})
    except Exception:
        assembled = ""
    return Prediction(chosen, label, float(lab[0, order[0]]), assembled,
                      [(bundle.labels[i], float(lab[0, i])) for i in order[:3]])


# ---------------------------------------------------------------------------------------------- files
def save_parser(folder: str | Path, result: TrainResult, extra: dict | None = None) -> Path:
    import torch

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    b = result.bundle
    state = {"format": MODEL_FORMAT, "format_version": MODEL_VERSION,
             "model": {k: v.detach().cpu() for k, v in b.model.state_dict().items()},
             "config": b.model.cfg.to_dict(), "schema": [b.schema.name, b.schema.version], "labels": list(b.labels),
             "prior": b.prior, "history": result.history, "step_seconds": result.step_seconds}
    path = folder / MODEL_FILE
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    summary = {k: state[k] for k in ("config", "schema", "labels", "prior", "history", "step_seconds")} | (extra or {})
    atomic_write_text(folder / "training.json", json.dumps(summary, indent=1) + "\n")
    return path


def load_parser(folder: str | Path) -> ParserBundle:
    """A model folder written by `save_parser` (or the parser.pt in it); ModelFileError otherwise."""
    import torch

    from parsing.model import ActionParser, ModelConfig

    folder = Path(folder)
    path = folder / MODEL_FILE if folder.is_dir() else folder
    if not path.is_file():
        raise MissingFileError(f"no {MODEL_FILE} here (train one with 'sportscap parse train')", path=path)
    if not zipfile.is_zipfile(path):
        raise ModelFileError("not a parsing model (not a torch zip archive)", path=path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:    # torch raises many types for damaged or foreign files
        raise ModelFileError(f"not a readable parsing model ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:160]})", path=path) from None
    if not isinstance(ck, dict) or ck.get("format") != MODEL_FORMAT:
        raise ModelFileError("not a sportscap parsing model", path=path)
    if int(ck.get("format_version", 0)) > MODEL_VERSION:
        raise newer_version_error("parsing model", ck["format_version"], str(MODEL_VERSION), path=path)
    try:
        schema = load_schema(ck["schema"][0])
        if schema.version != ck["schema"][1]:
            raise ModelFileError(f"trained with schema {ck['schema'][0]} {ck['schema'][1]}, this sportscap has "
                                 f"{schema.version}", path=path)
        model = ActionParser(ModelConfig.from_dict(ck["config"]))
        model.load_state_dict(ck["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelFileError(f"incomplete or inconsistent parsing model ({' '.join(str(exc).split())[:160]})",
                             path=path) from None
    model.eval()
    return ParserBundle(model, schema, tuple(ck["labels"]), dict(ck["prior"]), list(ck.get("history", [])))


def check_prior(bundle: ParserBundle, space, where: str | Path) -> None:
    """The prior must be the one the model was trained with (the P-stream reads its coefficients)."""
    from parsing.errors import ParsingError

    want = bundle.prior
    if not want:
        return
    if space is None or space.digest != want["digest"]:
        have = "none" if space is None else f"{space.name}@{space.version} (digest {space.digest[:19]})"
        raise ParsingError(f"the model was trained with prior {want['name']}@{want['version']} (digest "
                           f"{want['digest'][:19]}), not {have}", path=where, hint="pass that prior with --prior")
