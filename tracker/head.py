"""The spiking centre head (SpikeFET `conv_spike` + OSTrack `CenterPredictor`) and box decoding.

Three branches, score (1), offset (2) and size (2), each four [MultiSpike -> Conv3x3(bias) -> BN]
layers, e3 -> 256 -> 128 -> 64 -> 32, then a plain 1x1 conv on the BN output: with the stem,
the only conv whose input is not a spike tensor (as in SpikeFET's head).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .spiking import SpikeConv


class _SpikeConvBN(nn.Sequential):
    def __init__(self, in_ch: int, out_ch: int, levels: int) -> None:
        super().__init__(SpikeConv(in_ch, out_ch, 3, padding=1, bias=True, levels=levels), nn.BatchNorm2d(out_ch))


def _branch(in_ch: int, channels: tuple[int, ...], out_ch: int, levels: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in channels:
        layers.append(_SpikeConvBN(in_ch, width, levels))
        in_ch = width
    layers.append(nn.Conv2d(in_ch, out_ch, 1, bias=True))  # real-valued input: charged as MACs
    return nn.Sequential(*layers)


class CenterHead(nn.Module):
    """[B, C, F, F] search features -> score [B,1,F,F], size [B,2,F,F], offset [B,2,F,F].

    score and size: sigmoid clamped to [1e-4, 1 - 1e-4]; offset: raw (sub-cell shift).
    """

    def __init__(self, in_ch: int, channels: tuple[int, ...] = (256, 128, 64, 32), levels: int = 4) -> None:
        super().__init__()
        self.score_branch = _branch(in_ch, channels, 1, levels)
        self.offset_branch = _branch(in_ch, channels, 2, levels)
        self.size_branch = _branch(in_ch, channels, 2, levels)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, feat: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        score = torch.sigmoid(self.score_branch(feat)).clamp(1e-4, 1 - 1e-4)
        size = torch.sigmoid(self.size_branch(feat)).clamp(1e-4, 1 - 1e-4)
        offset = self.offset_branch(feat)
        return score, size, offset


def decode_boxes(score: Tensor, size: Tensor, offset: Tensor) -> tuple[Tensor, Tensor]:
    """Argmax decode (OSTrack `cal_bbox`): boxes [B, 4] as (cx, cy, w, h) normalised to the crop,
    and the peak score [B]. Offsets are added to the peak cell, sizes read at the peak."""
    b, _, h, w = score.shape
    peak, idx = score.flatten(1).max(dim=1)
    gather = idx.view(b, 1, 1).expand(b, 2, 1)
    size_at = size.flatten(2).gather(2, gather).squeeze(-1)
    offset_at = offset.flatten(2).gather(2, gather).squeeze(-1)
    col = (idx % w).to(score.dtype)
    row = torch.div(idx, w, rounding_mode="floor").to(score.dtype)
    cx = (col + offset_at[:, 0]) / w
    cy = (row + offset_at[:, 1]) / h
    return torch.stack([cx, cy, size_at[:, 0], size_at[:, 1]], dim=1), peak
