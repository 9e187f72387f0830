"""The monocular motion embedding network (SportsCap Sec. 4.1/4.3): model, losses, training, inference.

Public API: `train(TrainConfig)`, `infer(source, run, out)`, `make_synthetic(space, body_model, SynthConfig)`,
`MotionEmbeddingNet`, `PriorTables`, the losses and metrics; it reads the paired dataset with the `pairs`
stage (`pairs.read_pairs`). Torch-dependent names are imported on first use, so `import trainer` stays light.
"""
from __future__ import annotations

from core.lazy import lazy_getattr

from trainer.errors import CheckpointMismatchError, TrainerError

_LAZY = {
    "TrainConfig": "trainer.training", "TrainResult": "trainer.training", "train": "trainer.training",
    "InferResult": "trainer.inference", "infer": "trainer.inference", "read_frames": "trainer.inference",
    "SynthConfig": "trainer.synthetic", "make_synthetic": "trainer.synthetic",
    "MotionEmbeddingNet": "trainer.model", "Prediction": "trainer.model",
    "ResNet": "trainer.resnet", "make_resnet": "trainer.resnet", "BACKBONES": "trainer.resnet",
    "PriorTables": "trainer.prior",
    "LossWeights": "trainer.losses", "total_loss": "trainer.losses",
    "evaluate": "trainer.metrics", "pck": "trainer.metrics",
    "AugmentConfig": "trainer.augment", "augment_batch": "trainer.augment",
    "load_checkpoint": "trainer.checkpoint",
}

__all__ = ["CheckpointMismatchError", "TrainerError", *_LAZY]


__getattr__ = lazy_getattr(__name__, _LAZY)
