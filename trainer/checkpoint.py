"""Checkpoints: model + optimizer + RNG-free training position, with the prior and body model they need.

A checkpoint (torch.save of a dict, written atomically) records `format = "sportscap-checkpoint"`,
`format_version`, the training config, the step and epoch reached, the prior tables with their identity
(name@version, digest, representation, mode, classes) and the body model's id and digest, so that
`check_identity` can refuse a different prior or body model with a one-line error.
"""
from __future__ import annotations

from pathlib import Path

from core.atomic import atomic_path
from trainer.errors import CheckpointMismatchError, MissingFileError, TrainerError

__all__ = ["FORMAT", "FORMAT_VERSION", "check_identity", "load_checkpoint", "save_checkpoint"]

FORMAT = "sportscap-checkpoint"
FORMAT_VERSION = 1


def save_checkpoint(path: str | Path, state: dict) -> Path:
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(dict(state, format=FORMAT, format_version=FORMAT_VERSION), tmp)
    return path


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict:
    import torch

    path = Path(path)
    if not path.exists():
        raise MissingFileError("checkpoint not found", path=path, hint="train a run first with 'sportscap train'")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # torch raises many types for damaged files
        raise TrainerError(f"not a readable checkpoint ({type(exc).__name__}: {exc})", path=path) from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise TrainerError("not a sportscap checkpoint", path=path)
    if int(ck.get("format_version", 0)) > FORMAT_VERSION:
        raise TrainerError(f"checkpoint format version {ck.get('format_version')} is newer than this sportscap "
                           f"reads ({FORMAT_VERSION})", path=path, hint="upgrade sportscap")
    return ck


def check_identity(ck: dict, path: str | Path, prior: dict | None = None, body_digest: str | None = None) -> None:
    """Raise CheckpointMismatchError when `prior` (a PriorTables.identity) or `body_digest` differ from ck's."""
    have = ck["prior"]
    if prior is not None:
        for key in ("name", "version", "digest", "representation", "mode", "classes"):
            if have.get(key) != prior.get(key):
                raise CheckpointMismatchError(
                    f"checkpoint was trained with prior {have['name']}@{have['version']} "
                    f"(digest {str(have['digest'])[:19]}, {have['mode']}), not {prior['name']}@{prior['version']} "
                    f"(digest {str(prior['digest'])[:19]}, {prior['mode']}): {key} differs",
                    path=path, hint="use the prior it was trained with, or train a new run with another --out")
    if body_digest is not None and ck["body_model"]["digest"] != body_digest:
        raise CheckpointMismatchError(
            f"checkpoint was trained with body model {ck['body_model']['model_id']} "
            f"(digest {ck['body_model']['digest'][:12]}), not this one (digest {body_digest[:12]})",
            path=path, hint="pass the body model it was trained with (--body-model)")
