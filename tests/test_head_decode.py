"""Box decoding at the score peak and the Hanning window (OSTrack conventions)."""

import numpy as np
import torch

from tracker.head import CenterHead, decode_boxes
from tracker.runtime import hann2d


def test_decode_reads_size_and_offset_at_the_peak():
    f = 16
    score = torch.zeros(1, 1, f, f)
    score[0, 0, 5, 3] = 0.9  # row 5, col 3
    size = torch.zeros(1, 2, f, f)
    size[0, :, 5, 3] = torch.tensor([0.2, 0.3])
    offset = torch.zeros(1, 2, f, f)
    offset[0, :, 5, 3] = torch.tensor([0.25, 0.5])
    boxes, peak = decode_boxes(score, size, offset)
    assert torch.allclose(boxes[0], torch.tensor([3.25 / 16, 5.5 / 16, 0.2, 0.3]))
    assert float(peak[0]) == np.float32(0.9)


def test_hann_window_is_centred_and_zero_free():
    w = hann2d(16)
    assert w.shape == (16, 16) and w.min() > 0
    assert np.allclose(w, w.T) and np.allclose(w, w[::-1, ::-1])
    k = np.arange(1, 17)
    assert np.allclose(w[0], 0.5 * (1 - np.cos(2 * np.pi * k / 17)) * 0.5 * (1 - np.cos(2 * np.pi / 17)))


def test_head_outputs_are_bounded_as_in_spikefets_head():
    """Score and size are sigmoids clamped to [1e-4, 1 - 1e-4]; the offset is left raw."""
    torch.manual_seed(0)
    head = CenterHead(32, (16, 8, 8, 8)).eval()
    score, size, offset = head(torch.randn(2, 32, 8, 8) * 5)
    assert score.min() >= 1e-4 and score.max() <= 1 - 1e-4
    assert size.min() >= 1e-4 and size.max() <= 1 - 1e-4
    assert offset.shape == (2, 2, 8, 8)
