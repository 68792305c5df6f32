"""Focal, GIoU, L1 and similarity losses against hand-computed values."""

import math

import pytest
import torch

from training.losses import box_losses, giou, similarity_loss, weighted_focal_loss


def test_focal_loss_hand_computed():
    gt = torch.tensor([[1.0, 0.5], [0.0, 0.0]]).view(1, 1, 2, 2)
    pred = torch.tensor([[0.8, 0.3], [0.1, 0.2]]).view(1, 1, 2, 2)
    pos = math.log(0.8) * 0.2 ** 2
    neg = (math.log(0.7) * 0.3 ** 2 * 0.5 ** 4 + math.log(0.9) * 0.1 ** 2 + math.log(0.8) * 0.2 ** 2)
    assert float(weighted_focal_loss(pred, gt)) == pytest.approx(-(pos + neg), rel=1e-5)
    no_positive = torch.zeros(1, 1, 2, 2)
    assert float(weighted_focal_loss(pred, no_positive)) == pytest.approx(
        -sum(math.log(1 - p) * p ** 2 for p in (0.8, 0.3, 0.1, 0.2)), rel=1e-5)


def test_giou_identical_disjoint_and_nested_boxes():
    a = torch.tensor([[0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 2.0, 2.0]])
    b = torch.tensor([[0.0, 0.0, 1.0, 1.0], [2.0, 0.0, 3.0, 1.0], [0.5, 0.5, 1.5, 1.5]])
    g, iou = giou(a, b)
    assert torch.allclose(iou, torch.tensor([1.0, 0.0, 0.25]))
    # disjoint: enclosing box 3x1 = 3, union 2: GIoU = 0 - (3 - 2) / 3
    assert torch.allclose(g, torch.tensor([1.0, -1.0 / 3.0, 0.25]))


def test_box_losses_convert_and_clamp():
    pred = torch.tensor([[0.5, 0.5, 0.2, 0.4]])  # cx, cy, w, h -> xyxy (0.4, 0.3, 0.6, 0.7)
    gt = torch.tensor([[0.4, 0.3, 0.2, 0.4]])  # x, y, w, h: the same box
    out = box_losses(pred, gt)
    assert float(out["giou"]) == pytest.approx(0.0, abs=1e-6) and float(out["l1"]) == pytest.approx(0.0, abs=1e-6)
    outside = box_losses(pred, torch.tensor([[0.9, 0.3, 0.4, 0.4]]))  # GT clamped to x2 = 1
    assert float(outside["l1"]) == pytest.approx((0.5 + 0.0 + 0.4 + 0.0) / 4, rel=1e-5)


def test_similarity_is_mse_over_everything():
    a, b = torch.zeros(2, 3, 4), torch.ones(2, 3, 4) * 2
    assert float(similarity_loss(a, b)) == pytest.approx(4.0)
