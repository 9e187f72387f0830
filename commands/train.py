"""`sportscap train` (train the motion embedding network on a prior) and `sportscap train-synth` (render a
synthetic paired dataset from a prior's sub-motion spaces)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption, JsonOption, RegistryOption, Steps
from core.text import count

HELP = "Train the motion embedding network on a prior."
SYNTH_HELP = "Render a synthetic paired dataset from a prior."

PriorOption = Annotated[str, typer.Option("--prior", help="Prior: name@version, name@latest, an artifact .h5 or an SMES .json.")]


def train(
    prior: PriorOption,
    data: Annotated[Path, typer.Option("--data", help="Paired dataset folder (pairs.h5).")],
    out: Annotated[Path, typer.Option("--out", help="Run folder; an existing run there is resumed.")],
    epochs: Annotated[Optional[int], typer.Option(help="Epochs over the training frames (default: the library's 10).")] = None,
    batch_size: Annotated[Optional[int], typer.Option("--batch-size", help="Frames per step (default: the library's 32).")] = None,
    lr: Annotated[Optional[float], typer.Option("--lr", help="Adam learning rate (default: the library's 0.001).")] = None,
    backbone: Annotated[Optional[str], typer.Option(help="resnet18, resnet34, resnet50, resnet101 or resnet152 (default: the library's resnet18).")] = None,
    width: Annotated[Optional[int], typer.Option(help="ResNet stem channels (64 = the standard ResNets) (default: the library's 64).")] = None,
    device: Annotated[Optional[str], typer.Option(help="cpu or cuda (cuda trains the encoder in bfloat16 autocast) (default: the library's cpu).")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Seed of initialisation, data order and augmentation (default: the library's 0).")] = None,
    no_prior_loss: Annotated[bool, typer.Option("--no-prior-loss", help="Ablation: regress pose parameters directly, no L_prior.")] = False,
    space: Annotated[Optional[str], typer.Option(help="per-submotion (one space per class) or general (one space for all) (default: the library's per-submotion).")] = None,
    prior_target: Annotated[Optional[str], typer.Option("--prior-target", help="alpha_bar of L_prior: mean (paper) or gt (default: the library's mean).")] = None,
    no_augment: Annotated[bool, typer.Option("--no-augment", help="Turn off rotation/scale/flip augmentation.")] = False,
    w_prior: Annotated[Optional[float], typer.Option("--w-prior", help="Weight of L_prior (default: the library's 1.0).")] = None,
    w_data: Annotated[Optional[float], typer.Option("--w-data", help="Weight of L_data (default: the library's 10.0).")] = None,
    w_smpl: Annotated[Optional[float], typer.Option("--w-smpl", help="Weight of L_smpl (default: the library's 2.0).")] = None,
    w_cls: Annotated[Optional[float], typer.Option("--w-cls", help="Weight of the sub-motion cross-entropy (default: the library's 1.0).")] = None,
    class_weights: Annotated[Optional[str], typer.Option("--class-weights", help="Sub-motion cross-entropy: none (paper) or balanced (weights from the training label counts, for rare sub-motions) (default: the library's none).")] = None,
    val_every: Annotated[Optional[int], typer.Option("--val-every", help="Validate every N epochs (default: the library's 1).")] = None,
    body_model: BodyModelOption = "default",
    registry: RegistryOption = None,
    as_json: JsonOption = False,
) -> None:
    """Train the motion embedding network on a prior."""
    from trainer.actions import train as run_training, train_json

    res = run_training(prior=prior, data=data, out=out, epochs=epochs, batch_size=batch_size, lr=lr, backbone=backbone,
                       width=width, device=device, seed=seed, no_prior_loss=no_prior_loss, space=space,
                       prior_target=prior_target, augment=not no_augment, w_prior=w_prior, w_data=w_data,
                       w_smpl=w_smpl, w_cls=w_cls, val_every=val_every, body_model=body_model, registry=registry,
                       progress=not as_json, class_weights=class_weights)
    if as_json:
        typer.echo(json.dumps(train_json(res), indent=2))
        return
    for line in _train_lines(res):
        typer.echo(line)


def _train_lines(res) -> list[str]:
    m, b = res.metrics, res.baseline
    nan = float("nan")
    lines = [f"run {res.run}: {res.steps} steps, {count(res.epochs_done, 'epoch')}"
             f"{'' if res.finished else ' (stopped before the last epoch: run it again to resume)'}, "
             f"{res.seconds_per_step:.3f} s/step",
             f"held-out PCK@0.3 {m.get('pck@0.3', nan):.3f}  PCK@0.5 {m.get('pck@0.5', nan):.3f}  "
             f"(mean-pose baseline {b.get('pck@0.3', nan):.3f} / {b.get('pck@0.5', nan):.3f})"]
    more = []
    if "mpjpe_mm" in m:
        more.append(f"MPJPE {m['mpjpe_mm']:.1f} mm" + (f" (after Procrustes {m['pa_mpjpe_mm']:.1f} mm)"
                                                        if "pa_mpjpe_mm" in m else ""))
    if "submotion_accuracy" in m:
        more.append(f"sub-motion accuracy {100 * m['submotion_accuracy']:.1f} %")
    if more:
        lines.append("held-out " + ", ".join(more))
    per = m.get("per_submotion", {})
    if per:
        width = max(len("sub-motion"), *(len(k) for k in per))
        lines.append(f"  {'sub-motion':<{width}}  frames  PCK@0.3  PCK@0.5")
        for k, v in per.items():
            lines.append(f"  {k:<{width}}  {v.get('n', 0):>6}  {v.get('pck@0.3', nan):>7.3f}  {v.get('pck@0.5', nan):>7.3f}")
    lines.append(f"checkpoints in {res.run / 'checkpoints'}, figures in {res.run / 'metrics.json'}")
    return lines


def synth(
    prior: PriorOption,
    out: Annotated[Path, typer.Option("--out", help="Dataset folder to write (pairs.h5).")],
    n: Annotated[Optional[int], typer.Option("--n", help="Number of images (default: the library's 3000).")] = None,
    size: Annotated[Optional[int], typer.Option("--size", help="Crop size in pixels (the paper uses 256) (default: the library's 64).")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Random seed (default: the library's 0).")] = None,
    held_out: Annotated[Optional[float], typer.Option("--held-out", help="Share of frames marked held out (default: the library's 0.1).")] = None,
    yaw: Annotated[Optional[float], typer.Option("--yaw", help="Camera yaw range +-degrees around the body (180: all round) (default: the library's 180.0).")] = None,
    pitch: Annotated[Optional[float], typer.Option("--pitch", help="Camera pitch range +-degrees (default: the library's 30.0).")] = None,
    body_model: BodyModelOption = "default",
    registry: RegistryOption = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace a dataset already in --out.")] = False,
    as_json: JsonOption = False,
) -> None:
    """Render a synthetic paired dataset from a prior: images, 2D/3D joints, visibility, SMPL truth."""
    from trainer.actions import synthesize

    with Steps(enabled=not as_json) as steps:
        def start(plan) -> None:
            steps.start("render", f"rendering {count(plan.n, 'synthetic pair')} ({plan.size}x{plan.size} px) from "
                        f"{plan.prior}", plan.n, info=f"0/{plan.n} pairs")

        res = synthesize(prior, out, n=n, size=size, seed=seed, held_out=held_out, yaw=yaw, pitch=pitch,
                         body_model=body_model, registry=registry, overwrite=overwrite, start=start,
                         progress=lambda d, t: steps.update("render", d, info=f"{d}/{t} pairs"))
    if as_json:
        typer.echo(json.dumps(res.to_dict(), indent=2))
        return
    per = ", ".join(f"{m} {k}" for m, k in res.submotions.items())
    typer.echo(f"wrote {count(res.pairs, 'pair')} ({res.size}x{res.size} px, {res.held_out} held out; sub-motions: "
               f"{per}) to {res.path}")


def register(root: typer.Typer, name: str) -> None:
    root.command(name, help=HELP)(train)
    root.command(f"{name}-synth", help=SYNTH_HELP)(synth)
