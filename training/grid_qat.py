"""Grid-aware training: the forward and backward of each step see the spike-fed conv weights
rounded onto the int8 power-of-two grid (`tracker.grid`), the optimizer updates the float
("latent") weights, and the exported model is the rounded one. Rounding only at export costs
accuracy (measured on the demo model: synthetic AUC 71.2 -> 69.0); training through the
rounding lets the other weights and BatchNorm adapt to it. The gradient passes the rounding
unchanged (straight-through), as in BinaryConnect-style quantisation-aware training.
"""

from __future__ import annotations

import copy
from contextlib import contextmanager
from typing import Iterator

import torch
from torch import nn

from tracker.grid import snap_to_grid_, snap_weight, spike_fed_convs
from tracker.model import STATrack


@contextmanager
def grid_weights(model: nn.Module, enabled: bool = True) -> Iterator[None]:
    """Inside: spike-fed conv weights hold their grid values. On exit the float weights are put
    back, so wrap the forward *and* the backward, and step the optimizer after."""
    if not enabled:
        yield
        return
    convs = [conv for _, conv in spike_fed_convs(model)]
    latent = [conv.weight.detach().clone() for conv in convs]
    with torch.no_grad():
        for conv in convs:
            conv.weight.copy_(snap_weight(conv.weight))
    try:
        yield
    finally:
        with torch.no_grad():
            for conv, weight in zip(convs, latent):
                conv.weight.copy_(weight)


def exported_on_grid(model: STATrack) -> STATrack:
    """A copy of `model` with weights and biases of the spike-fed convs on the grid."""
    return snap_to_grid_(copy.deepcopy(model), model.config.spike_levels)
