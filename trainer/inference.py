"""Inference with a trained run: frames of a video or image folder -> per-frame SMPL parameters, 2D joints, overlay.

Each frame is centre-cropped to a square (the network expects a person-centred crop, as it was trained on;
there is no person detector here) and resized to the run's input size. Outputs in OUT:

- smpl.npz, with the keys and meaning of `sportscap fit export` (AMASS's convention, `body.amass`): poses
  (T, 156) SMPL-H order with zero hands (SMPL's hand joints in smpl_hand_pose (T, 6)), the root orientation
  turned from the camera frame (x right, y up, z toward the camera) into a Z-up world (x stays, y -> z,
  z -> -y: the camera looks along +Y; world_rotation (3, 3) records it); trans (T, 3) zeros (a
  weak-perspective camera gives no metric translation; cam holds it); betas (S,) the per-frame mean,
  betas_per_frame (T, S); mocap_framerate and mocap_frame_rate; gender "neutral" (unless the body-model file
  names one); surface_model_type the body model the betas belong to ("smpl", "smplh", or the model id with
  betas_note saying they are not SMPL betas), body_model_id, body_model_digest; plus joints2d (T, 25, 2)
  BODY_25 in frame pixels, joints3d (T, 24, 3) pelvis-centred metres in the camera frame, cam (T, 3) =
  (s, tx, ty) in normalized crop units, crop (T, 3) = (x0, y0, side) pixels, alpha (T, K) (embedding runs),
  submotion (T,) indices into submotion_names, and the prior's identity.
- overlay.webm (VP8, plays in browsers): the frames with the predicted 2D skeleton drawn on them.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from body.amass import amass_arrays
from core.atomic import atomic_write
from trainer.checkpoint import check_identity, load_checkpoint
from trainer.errors import MissingFileError, TrainerError, UserInputError
from trainer.losses import LossWeights
from trainer.prior import PriorTables
from trainer.skeleton import BODY25_EDGES

__all__ = ["InferResult", "infer", "read_frames"]

log = logging.getLogger(__name__)
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


@dataclass(frozen=True)
class InferResult:
    npz: Path
    overlay: Path | None
    frames: int
    submotions: dict[str, int]


def read_frames(source: str | Path) -> tuple[list[np.ndarray], float]:
    """RGB frames (H, W, 3) uint8 of a video file, an image file or a folder of images (name order); fps."""
    import cv2

    src = Path(source)
    if not src.exists():
        raise MissingFileError("input not found", path=src)
    if src.is_dir() or src.suffix.lower() in _IMAGE_SUFFIXES:
        files = sorted(p for p in src.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES) if src.is_dir() else [src]
        if not files:
            raise UserInputError("the folder holds no images (.png, .jpg, ...)", path=src)
        frames = []
        for p in files:
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise TrainerError("not a readable image", path=p)
            frames.append(img[..., ::-1].copy())
        return frames, 30.0
    cap = cv2.VideoCapture(str(src))
    if not cap.isOpened():
        raise TrainerError("not a readable video (or image) file", path=src)
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) or 30.0
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img[..., ::-1].copy())
    cap.release()
    if not frames:
        raise TrainerError("the video has no frames that can be decoded", path=src)
    return frames, fps


def _crops(frames: list[np.ndarray], size: int) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    crops = np.empty((len(frames), size, size, 3), np.uint8)
    boxes = np.empty((len(frames), 3), np.float32)
    for i, f in enumerate(frames):
        h, w = f.shape[:2]
        side = min(h, w)
        x0, y0 = (w - side) // 2, (h - side) // 2
        crops[i] = cv2.resize(f[y0:y0 + side, x0:x0 + side], (size, size), interpolation=cv2.INTER_AREA)
        boxes[i] = (x0, y0, side)
    return crops, boxes


def _write_overlay(path: Path, frames: list[np.ndarray], joints2d: np.ndarray, fps: float) -> Path:
    """The frames with the 2D skeleton drawn on them, as VP8 WebM (browsers refuse mp4v)."""
    import cv2

    from core.video import write_webm

    h, w = frames[0].shape[:2]
    r = max(2, int(round(min(h, w) / 120)))

    def drawn():
        for f, j in zip(frames, joints2d):
            img = np.ascontiguousarray(f[..., ::-1])
            pts = np.round(j).astype(int)
            for a, b in BODY25_EDGES:
                cv2.line(img, tuple(pts[a]), tuple(pts[b]), (0, 200, 255), max(1, r // 2), cv2.LINE_AA)
            for k in range(25):
                cv2.circle(img, tuple(pts[k]), r, (0, 0, 255), -1, cv2.LINE_AA)
            yield img

    return write_webm(drawn(), path, fps, bgr=True)


def infer(source: str | Path, run: str | Path, out: str | Path, *, submotion: str = "auto", device: str = "cpu",
          checkpoint: str = "best", prior: str | None = None, registry: str | None = None, body_model=None,
          overlay: bool = True, batch_size: int = 32) -> InferResult:
    """Run the network of `run` on `source`; write OUT/smpl.npz and OUT/overlay.webm.

    checkpoint: "best" (falls back to "last") or "last". prior: when given (name@version or path), the run
    must have been trained with exactly that prior. body_model: an object overriding the recorded spec.
    """
    import torch

    from trainer.training import TrainConfig, build_model, predict

    run = Path(run)
    ck_path = run / "checkpoints" / f"{checkpoint}.pt"
    if checkpoint == "best" and not ck_path.exists():
        ck_path = run / "checkpoints" / "last.pt"
    if not (run / "checkpoints").is_dir():
        raise MissingFileError("not a training run (no checkpoints/ folder)", path=run)
    ck = load_checkpoint(ck_path)
    tables = PriorTables.from_dict(ck["prior"])
    if prior is not None:
        import priors

        check_identity(ck, ck_path, PriorTables.from_space(priors.load(prior, registry=registry), tables.mode).identity)
    if body_model is None:
        from body import load_body_model

        body_model = load_body_model(ck["body_model"]["spec"])
    check_identity(ck, ck_path, None, str(body_model.digest))
    cfg_d = dict(ck["config"])
    cfg_d["weights"] = LossWeights(**cfg_d["weights"])
    cfg = TrainConfig(**cfg_d)
    model = build_model(tables, body_model, cfg)
    model.load_state_dict(ck["model"])
    dev = torch.device(device)
    model.to(dev)
    fixed = None if submotion == "auto" else tables.class_index(submotion)  # fail before decoding frames

    frames, fps = read_frames(source)
    size = int(ck["image_size"])
    crops, boxes = _crops(frames, size)
    t = {"images": torch.as_tensor(crops)}
    labels = None if fixed is None else torch.full((len(frames),), fixed, dtype=torch.long)
    p = predict(model, t, dev, batch_size=batch_size, submotion=labels)
    # normalized crop coords -> frame pixels
    j2d = (p["joints2d"] + 1.0) * 0.5 * boxes[:, None, 2:3] + boxes[:, None, :2]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    T = len(frames)
    arrays = amass_arrays(p["poses"].reshape(T, 24, 3), None, p["betas"].mean(0), body_model.arrays, rate_hz=fps,
                          from_frame="camera (x right, y up, z toward the camera)")
    arrays.update({
        "betas_per_frame": p["betas"].astype(np.float32),
        "joints2d": j2d.astype(np.float32), "joints3d": p["joints3d"].astype(np.float32),
        "cam": p["cam"].astype(np.float32), "crop": boxes, "submotion": p["used"].astype(np.int16),
        "submotion_names": np.array(tables.classes), "prior": np.array(f"{tables.name}@{tables.version}"),
        "prior_digest": np.array(tables.digest),
    })
    if "alpha" in p:
        arrays["alpha"] = p["alpha"].astype(np.float32)
    npz = out / "smpl.npz"
    with atomic_write(npz, "wb") as fh:
        np.savez(fh, **arrays)
    video = None
    if overlay:
        video = _write_overlay(out / "overlay.webm", frames, j2d, fps)
    counts = {name: int((p["used"] == i).sum()) for i, name in enumerate(tables.classes)}
    return InferResult(npz=npz, overlay=video, frames=T, submotions=counts)
