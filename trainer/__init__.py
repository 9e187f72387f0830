"""The monocular motion embedding network (SportsCap Sec. 4.1/4.3): data, model, losses, training, inference.

Public API: `train(TrainConfig)`, `infer(source, run, out)`, `make_synthetic(space, body_model, SynthConfig)`,
`read_pairs` / `write_pairs` (the sportscap-pairs dataset format), `MotionEmbeddingNet`, `PriorTables`,
the losses and metrics. Torch-dependent names are imported on first use, so `import trainer` stays light.
"""
from __future__ import annotations

from core.lazy import lazy_getattr

from trainer.errors import CheckpointMismatchError, DatasetFormatError, TrainerError

_LAZY = {
    "TrainConfig": "trainer.training", "TrainResult": "trainer.training", "train": "trainer.training",
    "InferResult": "trainer.inference", "infer": "trainer.inference", "read_frames": "trainer.inference",
    "SynthConfig": "trainer.synthetic", "make_synthetic": "trainer.synthetic",
    "PairedData": "trainer.dataset", "read_pairs": "trainer.dataset", "write_pairs": "trainer.dataset",
    "MotionEmbeddingNet": "trainer.model", "Prediction": "trainer.model",
    "ResNet": "trainer.resnet", "make_resnet": "trainer.resnet", "BACKBONES": "trainer.resnet",
    "PriorTables": "trainer.prior",
    "LossWeights": "trainer.losses", "total_loss": "trainer.losses",
    "evaluate": "trainer.metrics", "pck": "trainer.metrics",
    "AugmentConfig": "trainer.augment", "augment_batch": "trainer.augment",
    "load_checkpoint": "trainer.checkpoint",
}

__all__ = ["CheckpointMismatchError", "DatasetFormatError", "TrainerError", *_LAZY]


__getattr__ = lazy_getattr(__name__, _LAZY)
