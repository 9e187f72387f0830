"""Training the Motion Embedding Module: `train(TrainConfig) -> TrainResult`.

The run folder (spec: docs/run-folder-format.md) holds run.json (config, prior and body model identity,
dataset digest), checkpoints/last.pt and best.pt (atomic), history.json (one record per validation) and
metrics.json (the final evaluation, the mean-pose baseline, time per step).

Reproducibility: the model is initialised from `seed`; epoch e visits the training frames in the order
of a generator seeded from (seed, e); step s augments with a generator seeded from (seed, s). Together with
the checkpointed model, optimizer and step, a run killed and resumed from its last checkpoint ends with
the same weights as an uninterrupted one (on the same device; CPU kernels are deterministic).
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from core.atomic import atomic_write_text
from core.identity import sha256_file
from trainer.augment import AugmentConfig, augment_batch
from trainer.checkpoint import check_identity, load_checkpoint, save_checkpoint
from pairs.format import PairedData, dataset_file, read_pairs
from pairs.errors import DatasetFormatError
from trainer.errors import CheckpointMismatchError, UserInputError
from trainer.losses import LossWeights, class_balanced_weights, total_loss
from trainer.metrics import evaluate
from trainer.prior import MODES, PriorTables
from trainer.resnet import BACKBONES

__all__ = ["TrainConfig", "TrainResult", "build_model", "dataset_tensors", "predict", "train"]

log = logging.getLogger(__name__)

# Options that define what is trained: a resumed run must use the same values.
_IDENTITY = ("prior", "space", "backbone", "width", "hidden", "batch_size", "lr", "seed", "no_prior_loss",
             "prior_target", "augment", "weights", "held_out", "body_model", "class_weights")
CLASS_WEIGHTS = ("none", "balanced")


@dataclass(frozen=True)
class TrainConfig:
    """One training run. no_prior_loss: the paper's "w/o L_prior" ablation (pose parameters regressed
    directly, no L_prior). space: "per-submotion" or "general". prior_target: alpha_bar of L_prior,
    "mean" (the training set's mean coefficients, the paper) or "gt" (each frame's own coefficients).
    class_weights: the sub-motion cross-entropy unweighted ("none", the paper) or "balanced" (weights from the
    training frames' label counts, `losses.class_balanced_weights`: rare sub-motions count as much as common ones)."""

    prior: str
    data: str
    out: str
    epochs: int = 10
    batch_size: int = 32
    lr: float = 1e-3
    backbone: str = "resnet18"
    width: int = 64
    hidden: int = 512
    device: str = "cpu"
    seed: int = 0
    no_prior_loss: bool = False
    space: str = "per-submotion"
    prior_target: str = "mean"
    augment: bool = True
    weights: LossWeights = field(default_factory=LossWeights)
    held_out: float = 0.1
    body_model: str = "default"
    registry: str | None = None
    val_every: int = 1
    ckpt_every: int = 200
    max_steps: int | None = None    # stop (with a checkpoint) after this many steps in total
    progress: bool = True
    class_weights: str = "none"

    def check(self) -> "TrainConfig":
        if self.epochs < 1:
            raise UserInputError(f"--epochs must be at least 1, got {self.epochs}")
        if self.batch_size < 2:
            raise UserInputError(f"--batch-size must be at least 2 (batch norm), got {self.batch_size}")
        if not self.lr > 0:
            raise UserInputError(f"--lr must be positive, got {self.lr}")
        if self.backbone not in BACKBONES:
            raise UserInputError(f"--backbone must be one of {', '.join(BACKBONES)}, got {self.backbone!r}")
        if self.space not in MODES:
            raise UserInputError(f"--space must be one of {', '.join(MODES)}, got {self.space!r}")
        if self.prior_target not in ("mean", "gt"):
            raise UserInputError(f"--prior-target must be 'mean' or 'gt', got {self.prior_target!r}")
        if self.class_weights not in CLASS_WEIGHTS:
            raise UserInputError(f"--class-weights must be one of {', '.join(CLASS_WEIGHTS)}, got {self.class_weights!r}")
        if self.device not in ("cpu", "cuda") and not self.device.startswith("cuda:"):
            raise UserInputError(f"--device must be cpu or cuda, got {self.device!r}")
        return self

    def identity(self) -> dict:
        d = asdict(self)
        return {k: d[k] for k in _IDENTITY}


@dataclass(frozen=True)
class TrainResult:
    run: Path
    steps: int
    epochs_done: int
    finished: bool
    metrics: dict
    baseline: dict
    seconds_per_step: float


def _seeded(seed: int, stream: int, index: int):
    import torch

    g = torch.Generator()
    g.manual_seed((seed * 1_000_003 + stream * 7_919 + index) % (2 ** 63))
    return g


def dataset_tensors(data: PairedData, tables: PriorTables) -> dict:
    """The dataset as CPU tensors the step functions use (2D joints normalized to the crop's [-1, 1])."""
    import torch

    H, W = data.image_size
    if H != W:
        raise DatasetFormatError(f"crops must be square, got {H}x{W}", path=data.path)
    names = list(tables.classes)
    if names == ["general"]:
        lut = np.zeros(len(data.submotions) + 1, np.int64)
    else:
        unknown = sorted(set(data.submotions) - set(names))
        if unknown:
            log.warning("dataset sub-motions %s are not in prior %s@%s: no class supervision for them",
                        unknown, tables.name, tables.version)
        lut = np.array([names.index(s) if s in names else -1 for s in data.submotions] + [-1], np.int64)
    labels = lut[np.asarray(data.submotion, np.int64)]  # -1 indexes the trailing "unknown" entry
    out = {
        "images": torch.as_tensor(np.ascontiguousarray(data.images)),
        "joints2d": torch.as_tensor(data.joints2d * (2.0 / W) - 1.0, dtype=torch.float32),
        "visibility": torch.as_tensor(data.visibility.astype(np.int64)),
        "submotion": torch.as_tensor(labels),
    }
    if data.poses is not None:
        out["poses"] = torch.as_tensor(data.poses, dtype=torch.float32).view(-1, 24, 3)
        out["betas"] = torch.as_tensor(data.betas if data.betas is not None else np.zeros((len(data), 1)),
                                       dtype=torch.float32)
    if data.joints3d is not None:
        out["joints3d"] = torch.as_tensor(data.joints3d, dtype=torch.float32)
    return out


def _batch(t: dict, idx, device) -> dict:
    from trainer.model import normalize_images

    b = {k: v[idx].to(device) for k, v in t.items()}
    b["images"] = normalize_images(b["images"])
    return b


def build_model(tables: PriorTables, body_model, cfg: TrainConfig):
    """The network for `tables`; the body model is evaluated at the 11 surface keypoints' vertices only."""
    from trainer.model import MotionEmbeddingNet
    from trainer.skeleton import body25_layout

    lay = body25_layout(body_model)
    on_surface = lay.vertex_ids >= 0
    rows = np.full(25, -1, np.int64)
    rows[on_surface] = np.arange(int(on_surface.sum()))
    return MotionEmbeddingNet(tables, body_model.subset(lay.vertex_ids[on_surface]), lay.joint_matrix, rows,
                              backbone=cfg.backbone, width=cfg.width, hidden=cfg.hidden, direct_pose=cfg.no_prior_loss)


def predict(model, t: dict, device, batch_size: int = 64, submotion=None) -> dict:
    """Run `model` (eval mode) over all frames of `t`; numpy outputs. submotion: None (predicted) or (N,) labels."""
    import torch

    model.eval()
    outs: dict[str, list] = {k: [] for k in ("joints2d", "joints3d", "cls", "poses", "betas", "cam", "alpha", "used")}
    n = len(t["images"])
    with torch.no_grad():
        for s in range(0, n, batch_size):
            idx = torch.arange(s, min(n, s + batch_size))
            x = _batch({"images": t["images"]}, idx, device)["images"]
            m = None if submotion is None else submotion[idx].to(device)
            p = model(x, m)
            outs["joints2d"].append(p.joints2d.cpu().numpy())
            outs["joints3d"].append(p.joints3d.cpu().numpy())
            outs["cls"].append(p.logits.argmax(-1).cpu().numpy())
            outs["used"].append(p.submotion.cpu().numpy())
            outs["poses"].append(p.poses.cpu().numpy())
            outs["betas"].append(p.betas.cpu().numpy())
            outs["cam"].append(p.cam.cpu().numpy())
            if p.alpha is not None:
                outs["alpha"].append(p.alpha.cpu().numpy())
    return {k: np.concatenate(v) for k, v in outs.items() if v}


def _evaluate(model, t: dict, tables: PriorTables, device) -> dict:
    """Metrics decoding each frame in its labelled sub-motion's space (as trained; frames without a label use
    the classifier's), and under "auto" the same with every frame decoded in the predicted sub-motion."""
    gt3d = t["joints3d"].numpy() if "joints3d" in t else None
    args = (t["joints2d"].numpy(), t["visibility"].numpy(), t["submotion"].numpy(), tables.classes)
    p = predict(model, t, device, submotion=t["submotion"])
    out = evaluate(p["joints2d"], *args, p["cls"], p["joints3d"] if gt3d is not None else None, gt3d)
    if bool((t["submotion"] >= 0).any()) and len(tables.classes) > 1:
        q = predict(model, t, device)
        auto = evaluate(q["joints2d"], *args, q["cls"], q["joints3d"] if gt3d is not None else None, gt3d)
        out["auto"] = {k: v for k, v in auto.items() if k in ("pck@0.3", "pck@0.5", "mpjpe_mm", "pa_mpjpe_mm")}
    return out


def _subset(t: dict, idx: np.ndarray) -> dict:
    import torch

    ii = torch.as_tensor(idx)
    return {k: v[ii] for k, v in t.items()}


def _alpha_mean(tables: PriorTables, t: dict) -> np.ndarray:
    """(M, K) the training set's mean coefficients per class (zeros without pose ground truth)."""
    out = np.zeros((len(tables.classes), tables.max_components), np.float32)
    if "poses" not in t or tables.representation != "smpl_body":
        return out
    theta = t["poses"][:, 1:].reshape(-1, 69).numpy()
    m = t["submotion"].numpy()
    for i in range(len(tables.classes)):
        sel = m == i
        if sel.any():
            out[i] = tables.encode(theta[sel], np.full(sel.sum(), i)).mean(0)
    return out


def _recorded_seconds_per_step(run: Path) -> float:
    """The time per step an earlier session of this run recorded (0.0 if none): re-opening a finished run
    trains no step and must not overwrite it with zero."""
    try:
        return float(json.loads((run / "metrics.json").read_text()).get("seconds_per_step", 0.0))
    except (OSError, ValueError, TypeError, AttributeError):
        return 0.0


def _write_json(path: Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def train(cfg: TrainConfig, *, space=None, body_model=None) -> TrainResult:
    """Train (or resume) the run in `cfg.out`. space / body_model: objects that override `cfg.prior` /
    `cfg.body_model` (tests, notebooks); their identity is recorded all the same."""
    import torch

    cfg.check()
    run = Path(cfg.out)
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserInputError("--device cuda was asked for but torch sees no CUDA device", hint="use --device cpu")
    data_path = dataset_file(cfg.data)
    data = read_pairs(data_path)  # the cheapest check first
    if space is None:
        import priors

        space = priors.load(cfg.prior, registry=cfg.registry)
    if body_model is None:
        from body import load_body_model

        body_model = load_body_model(cfg.body_model)
    space.check_compatible(body_model)
    tables = PriorTables.from_space(space, cfg.space, spec=cfg.prior)
    data_digest = "sha256:" + sha256_file(data_path)  # the prefix is part of what checkpoints store
    body_id = {"model_id": str(body_model.model_id), "digest": str(body_model.digest), "spec": cfg.body_model}

    last = run / "checkpoints" / "last.pt"
    ck = None
    if last.exists():
        ck = load_checkpoint(last)
        check_identity(ck, last, tables.identity, body_id["digest"])
        if ck["dataset_digest"] != data_digest:
            raise CheckpointMismatchError(f"checkpoint was trained on another dataset (digest "
                                          f"{ck['dataset_digest'][:19]}), not {data_path}", path=last,
                                          hint="use the same --data, or a new --out")
        # an option added after a checkpoint was written counts as its default there
        defaults = {f.name: f.default for f in fields(TrainConfig) if f.default is not MISSING}
        diff = [k for k, v in cfg.identity().items() if json.dumps(ck["config"].get(k, defaults.get(k)), default=str)
                != json.dumps(v, default=str)]
        if diff:
            raise CheckpointMismatchError(f"run was started with other options (different: {', '.join(diff)})",
                                          path=last, hint="resume with the same options, or train into a new --out")

    t_all = dataset_tensors(data, tables)
    held = data.held_out(cfg.held_out, seed=0)
    train_idx, val_idx = np.flatnonzero(~held), np.flatnonzero(held)
    if len(train_idx) < cfg.batch_size:
        raise UserInputError(f"the dataset has {len(train_idx)} training frames, fewer than --batch-size "
                             f"{cfg.batch_size}", hint="use a smaller batch or a larger dataset")
    t_train, t_val = _subset(t_all, train_idx), _subset(t_all, val_idx)
    alpha_bar = torch.as_tensor(_alpha_mean(tables, t_train), device=device)
    mean2d = t_train["joints2d"].numpy().mean(0)
    baseline = {}
    if len(val_idx):  # every joint at its training-set mean (2D in the crop; 3D pelvis-centred)
        mean3d = (t_train["joints3d"] - t_train["joints3d"][:, :1]).numpy().mean(0) if "joints3d" in t_train else None
        baseline = evaluate(np.broadcast_to(mean2d, t_val["joints2d"].shape), t_val["joints2d"].numpy(),
                            t_val["visibility"].numpy(), t_val["submotion"].numpy(), tables.classes, None,
                            None if mean3d is None else np.broadcast_to(mean3d, t_val["joints3d"].shape),
                            None if mean3d is None else t_val["joints3d"].numpy())

    torch.manual_seed(cfg.seed)
    model = build_model(tables, body_model, cfg).to(device)
    model.amp = device.type == "cuda"
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    step, history, best = 0, [], -1.0
    if ck is None and len(val_idx):
        # second baseline: the untrained network = each class's mean 3D pose facing the camera, s = 1, t = 0
        init = _evaluate(model, t_val, tables, device)
        baseline["untrained"] = {k: init[k] for k in ("pck@0.3", "pck@0.5", "mpjpe_mm", "pa_mpjpe_mm") if k in init}
    if ck is not None:
        baseline = ck["baseline"]
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step, history, best = int(ck["step"]), list(ck["history"]), float(ck["best"])
        log.info("resuming %s at step %d", run, step)
    run.mkdir(parents=True, exist_ok=True)
    _write_json(run / "run.json", {"config": asdict(cfg), "prior": dict(tables.identity, spec=cfg.prior),
                                   "body_model": body_id, "dataset": {"path": str(data_path), "digest": data_digest,
                                                                      "n_train": len(train_idx),
                                                                      "n_val": len(val_idx)}})
    steps_per_epoch = len(train_idx) // cfg.batch_size  # drop the last partial batch (batch norm)
    total_steps = steps_per_epoch * cfg.epochs
    stop_at = total_steps if cfg.max_steps is None else min(total_steps, cfg.max_steps)
    aug = AugmentConfig() if cfg.augment else AugmentConfig.off()
    weights_t = torch.as_tensor(tables.weights, device=device)
    cls_w = None
    if cfg.class_weights == "balanced":
        cls_w = torch.as_tensor(class_balanced_weights(t_train["submotion"].numpy(), len(tables.classes)), device=device)
        log.info("sub-motion cross-entropy weights %s", dict(zip(tables.classes, cls_w.tolist())))
    comps, means, mask = model.components, model.means, model.mask

    def state(epoch_done: int) -> dict:
        return {"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step, "epoch": epoch_done,
                "history": history, "best": best, "config": asdict(cfg), "prior": tables.to_dict(),
                "body_model": body_id, "dataset_digest": data_digest, "image_size": data.image_size[0],
                "baseline": baseline}

    def validate(epoch: int) -> dict:
        metrics = _evaluate(model, t_val, tables, device) if len(val_idx) else {}
        rec = {"step": step, "epoch": epoch, **{k: v for k, v in metrics.items() if k != "per_submotion"}}
        history.append(rec)
        log.info("validation %s", rec)
        return metrics

    step_time, timed = 0.0, 0
    bar = _Progress(cfg.progress, stop_at, step)
    try:
        while step < stop_at:
            epoch, k = divmod(step, steps_per_epoch)
            order = torch.randperm(len(train_idx), generator=_seeded(cfg.seed, 1, epoch))
            model.train()
            while k < steps_per_epoch and step < stop_at:
                t0 = time.perf_counter()
                b = _batch(t_train, order[k * cfg.batch_size:(k + 1) * cfg.batch_size], device)
                b = augment_batch(b, aug, _seeded(cfg.seed, 2, step))
                labels = b["submotion"]
                pred = model(b["images"], labels)
                m = pred.submotion
                if "poses" in b:
                    b["theta"] = b["poses"][:, 1:].flatten(1)
                    b["has_gt"] = torch.ones(len(m), dtype=torch.bool, device=device)
                target = alpha_bar[m]
                if cfg.prior_target == "gt" and "theta" in b and tables.representation == "smpl_body":
                    target = torch.einsum("bd,bkd->bk", b["theta"] - means[m], comps[m]) * mask[m]
                losses = total_loss(pred, b, target, None if cfg.no_prior_loss else weights_t[m], cfg.weights, cls_w)
                opt.zero_grad(set_to_none=True)
                losses.total.backward()
                opt.step()
                step += 1
                k += 1
                step_time += time.perf_counter() - t0
                timed += 1
                bar.update(step, losses.as_floats())
                if step % cfg.ckpt_every == 0 and k < steps_per_epoch:
                    save_checkpoint(run / "checkpoints" / "last.pt", state(epoch))
            if k == steps_per_epoch:  # an epoch ended
                if (epoch + 1) % cfg.val_every == 0 or step == total_steps:
                    metrics = validate(epoch + 1)
                    score = metrics.get("pck@0.5", -1.0)
                    if score > best:
                        best = score
                        save_checkpoint(run / "checkpoints" / "best.pt", state(epoch + 1))
                save_checkpoint(run / "checkpoints" / "last.pt", state(epoch + 1))
                _write_json(run / "history.json", history)
        if step % steps_per_epoch:  # stopped mid-epoch by max_steps
            save_checkpoint(run / "checkpoints" / "last.pt", state(step // steps_per_epoch))
    finally:
        bar.close()
    finished = step >= total_steps
    final = _evaluate(model, t_val, tables, device) if len(val_idx) else {}
    sps = step_time / timed if timed else _recorded_seconds_per_step(run)   # a finished run re-opened
    summary = {"finished": finished, "step": step, "epochs": cfg.epochs, "metrics": final, "baseline_mean_pose": baseline,
               "best_pck@0.5": best, "seconds_per_step": sps, "prior": tables.identity, "body_model": body_id,
               "space": cfg.space, "no_prior_loss": cfg.no_prior_loss, "backbone": cfg.backbone}
    _write_json(run / "metrics.json", summary)
    _write_json(run / "history.json", history)
    return TrainResult(run=run, steps=step, epochs_done=step // steps_per_epoch, finished=finished, metrics=final,
                       baseline=baseline, seconds_per_step=sps)


class _Progress:
    """A rich progress bar on stderr (or nothing)."""

    def __init__(self, enabled: bool, total: int, done: int):
        self._p = None
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            console = Console(stderr=True)
            if not console.is_terminal:  # a log or a pipe: one line, not a bar's last frame
                console.print(f"training: {total} steps" + (f", resuming at step {done}" if done else ""),
                              markup=False, highlight=False)
                return
            self._p = Progress(TextColumn("train"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                               TextColumn("{task.fields[info]}"), console=console, transient=False)
            self._p.start()
            self._task = self._p.add_task("train", total=total, completed=done, info="")

    def update(self, step: int, losses: dict) -> None:
        if self._p is not None:
            self._p.update(self._task, completed=step,
                           info=f"loss {losses['total']:.3f} data {losses['data']:.3f} prior {losses['prior']:.3f}")

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()
