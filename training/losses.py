"""Tracking losses (OSTrack's focal, GIoU and L1) and the template similarity term (SpikeFET's L_sim)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def weighted_focal_loss(pred: Tensor, gt: Tensor) -> Tensor:
    """CenterNet focal loss, alpha 2, beta 4: positives where gt == 1; normalised by their count.

    pred, gt: [B, 1, H, W] or [B, H, W]; pred in (0, 1).
    """
    pred = pred.reshape(gt.shape).clamp(min=1e-12)
    pos = gt.eq(1).float()
    neg = 1.0 - pos
    pos_loss = (torch.log(pred) * (1 - pred) ** 2 * pos).sum()
    neg_loss = (torch.log((1 - pred).clamp(min=1e-12)) * pred ** 2 * (1 - gt) ** 4 * neg).sum()
    num_pos = pos.sum()
    if num_pos == 0:
        return -neg_loss
    return -(pos_loss + neg_loss) / num_pos


def cxcywh_to_xyxy(box: Tensor) -> Tensor:
    cx, cy, w, h = box.unbind(-1)
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], dim=-1)


def xywh_to_xyxy(box: Tensor) -> Tensor:
    x, y, w, h = box.unbind(-1)
    return torch.stack([x, y, x + w, y + h], dim=-1)


def giou(a: Tensor, b: Tensor) -> tuple[Tensor, Tensor]:
    """(GIoU, IoU) of xyxy boxes [N, 4] pairwise by row."""
    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    lt = torch.max(a[:, :2], b[:, :2])
    rb = torch.min(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=1)
    union = area_a + area_b - inter
    iou = inter / union.clamp(min=1e-7)
    enclose = (torch.max(a[:, 2:], b[:, 2:]) - torch.min(a[:, :2], b[:, :2])).clamp(min=0).prod(dim=1)
    return iou - (enclose - union) / enclose.clamp(min=1e-7), iou


def box_losses(pred_cxcywh: Tensor, gt_xywh: Tensor) -> dict[str, Tensor]:
    """GIoU loss, L1 and mean IoU between predicted (cx,cy,w,h) and GT (x,y,w,h), both normalised.

    GT boxes are clamped to [0, 1] after conversion, as OSTrack does."""
    pred = cxcywh_to_xyxy(pred_cxcywh)
    gt = xywh_to_xyxy(gt_xywh).clamp(0.0, 1.0)
    g, iou = giou(pred, gt)
    return {"giou": (1.0 - g).mean(), "l1": F.l1_loss(pred, gt), "iou": iou.detach().mean()}


def similarity_loss(template1_tokens: Tensor, template2_tokens: Tensor) -> Tensor:
    """MSE between the two templates' backbone-output tokens, mean over B x C x N."""
    return F.mse_loss(template1_tokens, template2_tokens)
