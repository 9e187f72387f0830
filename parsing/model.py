"""The Action Parsing Module (SportsCap Sec. 4.2) in plain torch: J-, B- and P-streams, SAMB or a black-box head.

- J-stream / B-stream: spatio-temporal graph convolutions over the SMPL 24-joint skeleton on 90 frames, with the
  adaptive adjacency of 2s-AGCN (Shi et al. 2019): A_k (fixed: self, toward the root, away from it, each
  normalized) + B_k (learned, starts at zero) + C_k (data-dependent, softmax of embedded-node similarity). The
  J-stream's nodes are joints, the B-stream's are bones (each bone is the node of its child joint).
- P-stream: 1D residual convolutions over the per-frame pose coefficients alpha (all sub-motion spaces), to a
  256-D feature.
- SAMB (Semantic Attribute Mapping Block): two FC layers per attribute (its logits), the attributes' outputs
  stacked, two more FC layers to the action label. Loss L_attr + 2 L_task (L_attr: the attributes' summed
  cross-entropy).
- Black-box head: two FC layers straight to the label, no attribute loss (the paper's ablation). Its attributes
  are read off the predicted label through the grammar.

Sizes are small (a CPU trains it in minutes); `ModelConfig.channels` sets the graph-conv widths (the paper's
10-layer 2s-AGCN is 64x4, 128x3, 256x3).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from body.arrays import SMPL_PARENTS

__all__ = ["ModelConfig", "ActionParser", "skeleton_partitions", "parsing_loss", "STREAMS", "HEADS"]

STREAMS = ("J", "J+B", "J+B+P")
HEADS = ("samb", "blackbox")
SAMB_INPUTS = ("log_softmax", "logits", "softmax")


@dataclass(frozen=True)
class ModelConfig:
    streams: str = "J+B+P"
    head: str = "samb"
    channels: tuple[int, ...] = (24, 48)           # one ST-GCN block each; blocks after the first halve the time axis
    temporal_kernel: int = 5
    pool: int = 3                                  # the graph streams average 90 frames to 90 / pool first (CPU cost)
    p_channels: int = 64
    p_dim: int = 256
    attr_hidden: int = 64
    task_hidden: int = 128
    dropout: float = 0.2
    task_weight: float = 2.0                       # L = L_attr + task_weight L_task (the paper's 2)
    # what SAMB stacks for its label layers: the attribute FC outputs as log-probabilities (default), raw, or
    # as probabilities (the first version; its label head was capped by the uncertain twist count, see README)
    samb_input: str = "log_softmax"
    frames: int = 90
    alpha_dim: int = 0                             # P-stream input channels (sum of the prior's components)
    attr_sizes: tuple[int, ...] = ()
    num_labels: int = 0

    def __post_init__(self):
        if self.streams not in STREAMS:
            raise ValueError(f"streams must be one of {STREAMS}, got {self.streams!r}")
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {HEADS}, got {self.head!r}")
        if self.samb_input not in SAMB_INPUTS:
            raise ValueError(f"samb_input must be one of {SAMB_INPUTS}, got {self.samb_input!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        d = {"samb_input": "softmax"} | dict(d)        # models saved before the option stacked probabilities
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def skeleton_partitions(parents=SMPL_PARENTS) -> np.ndarray:
    """(3, V, V): self, centripetal and centrifugal edges, each column-normalized (ST-GCN's spatial
    partitioning). Convention of `AdaptiveGraphConv`: out[w] = sum_v x[v] A[v, w]."""
    V = len(parents)
    A = np.zeros((3, V, V), np.float32)
    A[0] = np.eye(V)
    for c, p in enumerate(parents):
        if p >= 0:
            A[1, c, p] = 1.0       # the parent gathers its children: toward the root
            A[2, p, c] = 1.0       # the child gathers its parent: away from it
    for k in (1, 2):
        deg = A[k].sum(axis=0, keepdims=True)
        A[k] = np.where(deg > 0, A[k] / np.maximum(deg, 1), 0.0)
    return A


class AdaptiveGraphConv(nn.Module):
    """2s-AGCN's spatial layer: sum over partitions k of W_k x (A_k + B_k + C_k(x)). The K partitions' 1x1
    convolutions run as one convolution with K times the output channels (fewer, larger calls on a CPU)."""

    def __init__(self, c_in: int, c_out: int, A: np.ndarray, embed: int = 8):
        super().__init__()
        self.register_buffer("A", torch.as_tensor(A))
        K, V, _ = A.shape
        self.K, self.E, self.c_out = K, embed, c_out
        self.B = nn.Parameter(torch.zeros(K, V, V))
        self.theta = nn.Conv2d(c_in, K * embed, 1)
        self.phi = nn.Conv2d(c_in, K * embed, 1)
        self.W = nn.Conv2d(c_in, K * c_out, 1)
        self.bn = nn.BatchNorm2d(c_out)
        self.down = nn.Identity() if c_in == c_out else nn.Sequential(nn.Conv2d(c_in, c_out, 1), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:          # x (N, C, T, V)
        N, C, T, V = x.shape
        K, E = self.K, self.E
        a = self.theta(x).reshape(N, K, E, T, V).permute(0, 1, 4, 2, 3).reshape(N, K, V, E * T)
        b = self.phi(x).reshape(N, K, E * T, V)
        Ck = torch.softmax(a @ b / (E * T), dim=-2)                         # (N, K, V, V): out w <- in v
        adj = self.A + self.B + Ck
        y = torch.einsum("nkctv,nkvw->nctw", self.W(x).reshape(N, K, self.c_out, T, V), adj)
        return F.relu(self.bn(y) + self.down(x))


class STGCNBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, A: np.ndarray, kernel: int, stride: int, dropout: float):
        super().__init__()
        self.gcn = AdaptiveGraphConv(c_in, c_out, A)
        self.tcn = nn.Sequential(nn.Conv2d(c_out, c_out, (kernel, 1), (stride, 1), ((kernel - 1) // 2, 0)),
                                 nn.BatchNorm2d(c_out), nn.Dropout(dropout))
        self.res = (nn.Identity() if c_in == c_out and stride == 1 else
                    nn.Sequential(nn.Conv2d(c_in, c_out, 1, (stride, 1)), nn.BatchNorm2d(c_out)))

    def forward(self, x):
        return F.relu(self.tcn(self.gcn(x)) + self.res(x))


class GraphStream(nn.Module):
    """(N, 3, T, V) -> (N, C_last): data BN over (channel, node), ST-GCN blocks, global average pooling."""

    def __init__(self, cfg: ModelConfig, A: np.ndarray):
        super().__init__()
        V = A.shape[1]
        self.data_bn = nn.BatchNorm1d(3 * V)
        layers, c = [], 3
        for i, co in enumerate(cfg.channels):
            layers.append(STGCNBlock(c, co, A, cfg.temporal_kernel, 2 if i > 0 else 1, cfg.dropout))
            c = co
        self.blocks = nn.Sequential(*layers)
        self.out_dim = c
        self.pool = cfg.pool

    def forward(self, x):
        if self.pool > 1:
            x = F.avg_pool2d(x, (self.pool, 1), ceil_mode=True)
        N, C, T, V = x.shape
        x = self.data_bn(x.permute(0, 1, 3, 2).reshape(N, C * V, T)).reshape(N, C, V, T).permute(0, 1, 3, 2)
        return self.blocks(x).mean(dim=(2, 3))


class ResBlock1d(nn.Module):
    def __init__(self, c: int, kernel: int = 5, stride: int = 1):
        super().__init__()
        self.body = nn.Sequential(nn.Conv1d(c, c, kernel, stride, kernel // 2), nn.BatchNorm1d(c), nn.ReLU(),
                                  nn.Conv1d(c, c, kernel, 1, kernel // 2), nn.BatchNorm1d(c))
        self.skip = nn.Identity() if stride == 1 else nn.Sequential(nn.Conv1d(c, c, 1, stride), nn.BatchNorm1d(c))

    def forward(self, x):
        return F.relu(self.body(x) + self.skip(x))


class PoseStream(nn.Module):
    """(N, K, T) alpha -> (N, p_dim): input BN, a 1D conv stem, three residual blocks, pooling, FC."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        c = cfg.p_channels
        self.net = nn.Sequential(nn.BatchNorm1d(cfg.alpha_dim), nn.Conv1d(cfg.alpha_dim, c, 5, 1, 2),
                                 nn.BatchNorm1d(c), nn.ReLU(), ResBlock1d(c), ResBlock1d(c, stride=2),
                                 ResBlock1d(c, stride=2))
        self.fc = nn.Linear(c, cfg.p_dim)
        self.out_dim = cfg.p_dim

    def forward(self, a):
        return F.relu(self.fc(self.net(a).mean(dim=2)))


class ActionParser(nn.Module):
    """forward(joints (N, T, V, 3), alpha (N, T, K) or None) -> {"attrs": [logits per attribute] (SAMB only),
    "label": logits (N, num_labels)}."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        A = skeleton_partitions()
        self.j = GraphStream(cfg, A)
        self.b = GraphStream(cfg, A) if "B" in cfg.streams else None
        self.p = PoseStream(cfg) if "P" in cfg.streams else None
        if self.p is not None and cfg.alpha_dim <= 0:
            raise ValueError("a P-stream needs alpha_dim > 0")
        dim = self.j.out_dim + (self.b.out_dim if self.b else 0) + (self.p.out_dim if self.p else 0)
        self.drop = nn.Dropout(cfg.dropout)
        if cfg.head == "samb":
            self.attr_heads = nn.ModuleList(
                nn.Sequential(nn.Linear(dim, cfg.attr_hidden), nn.ReLU(), nn.Linear(cfg.attr_hidden, n))
                for n in cfg.attr_sizes)
            self.task = nn.Sequential(nn.Linear(sum(cfg.attr_sizes), cfg.task_hidden), nn.ReLU(),
                                      nn.Linear(cfg.task_hidden, cfg.num_labels))
        else:
            self.task = nn.Sequential(nn.Linear(dim, cfg.task_hidden), nn.ReLU(),
                                      nn.Linear(cfg.task_hidden, cfg.num_labels))

    def forward(self, joints: torch.Tensor, alpha: torch.Tensor | None = None) -> dict:
        x = joints.permute(0, 3, 1, 2)                              # (N, 3, T, V)
        feats = [self.j(x)]
        if self.b is not None:
            parents = torch.as_tensor(np.maximum(np.array(SMPL_PARENTS), 0), device=x.device)
            bone = x - x[..., parents]
            bone[..., 0] = 0.0
            feats.append(self.b(bone))
        if self.p is not None:
            feats.append(self.p(alpha.permute(0, 2, 1)))
        h = self.drop(torch.cat(feats, dim=1))
        if self.cfg.head == "samb":
            attrs = [head(h) for head in self.attr_heads]
            # the stacked attribute outputs are all the task layers see: the label is a function of the
            # attributes, as the grammar says. As log-probabilities a linear layer can already add up a label's
            # attribute evidence (the grammar's joint log-probability); probabilities near 0.5 (an unsure twist
            # count) lose that and the label head does worse than the grammar reading the same attributes.
            act = {"log_softmax": lambda a: torch.log_softmax(a, dim=1), "logits": lambda a: a,
                   "softmax": lambda a: torch.softmax(a, dim=1)}[self.cfg.samb_input]
            stacked = torch.cat([act(a) for a in attrs], dim=1)
            return {"attrs": attrs, "label": self.task(stacked)}
        return {"attrs": [], "label": self.task(h)}


def parsing_loss(out: dict, attr_targets: torch.Tensor, label_targets: torch.Tensor, cfg: ModelConfig):
    """L_attr + task_weight L_task (SAMB); L_task alone for the black box. attr_targets (N, A) long."""
    task = F.cross_entropy(out["label"], label_targets)
    if not out["attrs"]:
        return task, {"task": float(task.detach())}
    attr = sum(F.cross_entropy(lg, attr_targets[:, i]) for i, lg in enumerate(out["attrs"]))
    return attr + cfg.task_weight * task, {"attr": float(attr.detach()), "task": float(task.detach())}
