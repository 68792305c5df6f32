"""AMIM: adaptive mutual-information maximisation between the template image and its deep
spiking features (paper §3.4; TATrack's JSD estimator; the paper's adaptive weighting, with our
own defaults for what the paper leaves open: lambda_max, the EMA momentum, a warm-up).

  I_JSD = E_P[-sp(-T(Z, t_Z))] - E_{PxP}[sp(T(Z', t_Z))],   Z' = the batch rolled by one
  L_MI  = -lambda_MI * I_JSD
  ADW:  Delta = tanh(eta * (EMA(L_giou) - L_giou)),  lambda_MI = clamp(lambda_base - beta * Delta, 0, lambda_max)

T_theta is a training-only ANN (ReLU) and is not part of the tracker.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import LossConfig


class GlobalStatisticsNetwork(nn.Module):
    """T_theta(Z, t_Z) -> one score per sample.

    kind 'flat' is TATrack's: the flattened image and features concatenated into a 3-layer MLP
    (49,152 + 64C inputs at 128 px, ~33M parameters for C = 240). kind 'conv' (the default,
    our choice: the paper does not describe its T_theta) first reduces the image with a small strided conv encoder, so the first Linear
    no longer dominates training memory.
    """

    def __init__(self, image_size: int, feat_channels: int, feat_tokens: int, hidden: int = 512,
                 kind: str = "conv") -> None:
        super().__init__()
        self.kind = kind
        if kind == "flat":
            self.encoder: nn.Module = nn.Flatten()
            image_dim = 3 * image_size * image_size
        elif kind == "conv":
            self.encoder = nn.Sequential(
                nn.Conv2d(3, 16, 4, stride=4), nn.ReLU(inplace=True),
                nn.Conv2d(16, 32, 4, stride=4), nn.ReLU(inplace=True),
                nn.Flatten(),
            )
            image_dim = 32 * (image_size // 16) ** 2
        else:
            raise ValueError(f"statistics network kind must be 'conv' or 'flat', got {kind!r}")
        self.mlp = nn.Sequential(
            nn.Linear(image_dim + feat_channels * feat_tokens, hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, 1),
        )

    def forward(self, image: Tensor, features: Tensor) -> Tensor:
        """image [B, 3, S, S], features [B, C, N] -> [B]."""
        return self.mlp(torch.cat([self.encoder(image), features.flatten(1)], dim=1)).squeeze(1)


def jsd_mi_estimate(stat_net: nn.Module, image: Tensor, features: Tensor) -> Tensor:
    """I_JSD with negatives made by rolling the images one place in the batch (needs B >= 2)."""
    if image.shape[0] < 2:
        raise ValueError("the JSD estimator needs a batch of at least 2 to form negatives")
    positive = stat_net(image, features)
    negative = stat_net(torch.roll(image, shifts=1, dims=0), features)
    return (-F.softplus(-positive)).mean() - F.softplus(negative).mean()


class AdaptiveMIWeight:
    """lambda_MI per step for mi = none | fixed | adaptive (the paper's ablation rows).

    The EMA starts at the first batch's GIoU loss; Delta uses the EMA of the batches before
    the current one, then the EMA takes the current batch in. lambda stays at lambda_base for
    the first `mi_warmup_steps` steps while the EMA settles (our choice, as are lambda_max and the
    EMA momentum: the paper gives neither).
    """

    def __init__(self, cfg: LossConfig) -> None:
        self.cfg = cfg
        self.ema: float | None = None
        self.steps = 0

    def __call__(self, giou_loss: float) -> float:
        cfg = self.cfg
        if cfg.mi == "none":
            return 0.0
        if not math.isfinite(giou_loss):  # a broken batch leaves the running statistics alone
            return cfg.lambda_base
        if self.ema is None:
            self.ema = giou_loss
        delta = math.tanh(cfg.eta * (self.ema - giou_loss))
        self.ema = cfg.ema_momentum * self.ema + (1.0 - cfg.ema_momentum) * giou_loss
        self.steps += 1
        if cfg.mi == "fixed" or self.steps <= cfg.mi_warmup_steps:
            return cfg.lambda_base
        return min(max(cfg.lambda_base - cfg.beta * delta, 0.0), cfg.lambda_max)

    def state_dict(self) -> dict:
        return {"ema": self.ema, "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.ema, self.steps = state["ema"], int(state["steps"])
