"""The loss module ("actor", pytracking): model forward, box decode at the predicted peak, and
L = focal + 2 GIoU + 5 L1 + 0.5 L_sim + lambda_MI * L_MI (the STATrack paper's total loss). The
trainer knows only that it returns a loss and a dict of statistics."""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor, nn

from tracker.head import decode_boxes
from tracker.model import STATrack

from .amim import GlobalStatisticsNetwork, jsd_mi_estimate
from .config import LossConfig
from .losses import box_losses, similarity_loss, weighted_focal_loss


class STATrackActor(nn.Module):
    def __init__(self, model: STATrack, cfg: LossConfig) -> None:
        super().__init__()
        self.model = model
        self.cfg = cfg
        mc = model.config
        self.stat_net = (GlobalStatisticsNetwork(mc.template_size, mc.embed_dims[3], mc.template_feat ** 2,
                                                 cfg.statistics_hidden, cfg.statistics_network)
                         if cfg.mi != "none" else None)

    def forward(self, batch: dict[str, Tensor], mi_weight: Callable[[Tensor], float]) -> tuple[Tensor, dict[str, float]]:
        """`mi_weight` maps this batch's (detached) GIoU loss to lambda_MI (ADW, or a constant)."""
        cfg = self.cfg
        out = self.model(batch["template1"], batch["template2"], batch["search"])
        boxes, _ = decode_boxes(out.score, out.size, out.offset)  # training decodes at the predicted peak too
        focal = weighted_focal_loss(out.score, batch["heatmap"])
        box = box_losses(boxes, batch["search_box"])
        sim = similarity_loss(out.template1_tokens, out.template2_tokens)
        total = cfg.focal_weight * focal + cfg.giou_weight * box["giou"] + cfg.l1_weight * box["l1"] \
            + cfg.similarity_weight * sim
        stats = {"focal": float(focal.detach()), "giou": float(box["giou"].detach()), "l1": float(box["l1"].detach()),
                 "sim": float(sim.detach()), "iou": float(box["iou"])}
        lam = mi_weight(box["giou"].detach())
        stats["lambda_mi"] = lam
        if self.stat_net is not None:
            mi = jsd_mi_estimate(self.stat_net, batch["template1"], out.template1_tokens)
            total = total - lam * mi  # L_MI = -lambda * I_JSD
            stats["mi_estimate"] = float(mi.detach())
        stats["loss"] = float(total.detach())
        return total, stats


def finite_or_raise(loss: Tensor, step: int) -> None:
    if not torch.isfinite(loss):
        raise FloatingPointError(f"loss is {float(loss)} at step {step}; lower optim.lr or check the data")
