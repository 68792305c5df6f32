"""STATrack: fully spiking RGB tracker (Zhong et al., "Fully Spiking Neural Networks with Target
Awareness for Energy-Efficient UAV Tracking", arXiv 2603.27493).

STATrack = E-SpikeFormer backbone without classifier + RPM position/type encodings + the
spiking centre head (this sum gives the paper's 12.6M / 7.4M parameters). Forward pass (as in
SpikeFET, RGB only):
  1. compose two templates and the search crop on one RPM canvas,
  2. conv stages and downsample3 (stride 16),
  3. add position and type encodings at each crop's place,
  4. block3 x6 -> downsample4 -> block4 x2,
  5. split back into search [B,e3,F,F] and template features [B,e3,f,f] x2,
  6. the centre head on the search features.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from . import rpm
from .backbone import ESpikeFormer, count_parameters
from .config import ModelConfig, get_config
from .head import CenterHead
from .spiking import set_spike_mode


@dataclass
class STATrackOutput:
    """score [B,1,F,F]; size, offset [B,2,F,F]; tokens [B,e3,N] at the backbone output."""

    score: Tensor
    size: Tensor
    offset: Tensor
    search_tokens: Tensor
    template1_tokens: Tensor
    template2_tokens: Tensor


class STATrack(nn.Module):
    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        levels = config.spike_levels
        self.backbone = ESpikeFormer(config.embed_dims, config.num_heads, levels)
        self.encoding = rpm.RPMEncoding(config.embed_dims[2], config.template_feat, config.num_type_embeddings)
        self.head = CenterHead(config.embed_dims[3], config.head_channels, levels)

    # -- inference modes -------------------------------------------------------------------
    def set_spike_mode(self, unfold: bool) -> "STATrack":
        """True: every spike-fed layer runs on T binary steps; False: one pass on integer counts."""
        set_spike_mode(self, unfold)
        return self

    def draw_placements(self, batch: int, device: torch.device | None = None) -> Tensor:
        """Training: one orientation per batch (LR or TB), one side per sample (SpikeFET's RPM)."""
        orientation = 0
        if self.config.rpm_random_orientation:
            orientation = int(torch.randint(0, 2, (1,)).item())
        side = torch.randint(0, 2, (batch,), device=device)
        return side + 2 * orientation

    def fixed_placements(self, batch: int, device: torch.device | None = None) -> Tensor:
        return torch.full((batch,), self.config.rpm_inference_placement, dtype=torch.long, device=device)

    # -- forward -----------------------------------------------------------------------------
    def forward(self, template1: Tensor, template2: Tensor, search: Tensor,
                placements: Tensor | None = None) -> STATrackOutput:
        """templates [B,3,t,t], search [B,3,2t,2t], ImageNet-normalised RGB."""
        batch = search.shape[0]
        if placements is None:
            placements = (self.draw_placements(batch, search.device) if self.training
                          else self.fixed_placements(batch, search.device))
        canvas = rpm.compose(template1, template2, search, placements)
        feat = self.backbone.forward_conv_stages(canvas)
        feat = self.encoding(feat, placements)
        feat = self.backbone.forward_transformer_stages(feat)
        x, z0, z1 = rpm.split(feat, placements, self.config.template_feat)
        score, size, offset = self.head(x)
        return STATrackOutput(score, size, offset, x.flatten(2), z0.flatten(2), z1.flatten(2))

    def num_parameters(self) -> int:
        return count_parameters(self)


def build_model(name_or_config: str | ModelConfig) -> STATrack:
    """A freshly initialised model from a named variant or a config."""
    config = get_config(name_or_config) if isinstance(name_or_config, str) else name_or_config
    return STATrack(config)


def statrack() -> STATrack:
    """STATrack: E-SpikeFormer-10M backbone, 12.6M parameters."""
    return build_model("statrack")


def statrack_s() -> STATrack:
    """STATrack-S: E-SpikeFormer-5.1M backbone, 7.4M parameters."""
    return build_model("statrack_s")


def statrack_tiny() -> STATrack:
    """Narrow 64/128 variant for tests."""
    return build_model("statrack_tiny")
