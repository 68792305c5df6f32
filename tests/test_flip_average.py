"""RuntimeConfig.flip_average: the network's maps averaged with those of the mirrored crops.

The pairing of mirror cells with original cells follows the training heatmap's convention
(cell c is position c on the feature grid), so it is pinned against training's own labels."""

import numpy as np
import pytest
import torch

from tests.conftest import textured_frame
from tracker.head import decode_boxes
from tracker.model import STATrackOutput, build_model
from tracker.runtime import RuntimeConfig, SpikingTracker, average_with_mirror
from training.processing import gaussian_heatmap

FEAT = 8


def label_maps(box_norm: np.ndarray) -> STATrackOutput:
    """The maps a network that had learned its training targets exactly would answer."""
    x, y, w, h = box_norm
    cols, rows = np.meshgrid(np.arange(FEAT), np.arange(FEAT))
    offset = np.stack([(x + w / 2) * FEAT - cols, (y + h / 2) * FEAT - rows])
    size = np.broadcast_to(np.array([w, h]).reshape(2, 1, 1), (2, FEAT, FEAT))
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None]
    empty = torch.zeros(1, 1, 1)
    return STATrackOutput(t(gaussian_heatmap(box_norm, FEAT)[None]),
                          t(size), t(offset), empty, empty, empty)


@pytest.mark.parametrize("centre_x", [0.22, 0.40, 0.53, 0.61, 0.87])
def test_mirror_peak_pairs_with_the_original_peak(centre_x):
    box = np.array([centre_x - 0.1, 0.3, 0.2, 0.25])
    mirrored_box = np.array([1.0 - box[0] - box[2], box[1], box[2], box[3]])
    original, mirrored = label_maps(box), label_maps(mirrored_box)
    score, size, offset = average_with_mirror(original, mirrored)
    # both views agree cell for cell (column 0 has no partner and keeps the original's)
    assert torch.allclose(score, original.score, atol=1e-6)
    assert torch.allclose(offset, original.offset, atol=1e-5)
    boxes, peak = decode_boxes(score, size, offset)
    assert float(peak) == pytest.approx(1.0)
    assert np.allclose(boxes[0].numpy(), [centre_x, 0.3 + 0.125, 0.2, 0.25], atol=1e-5)


def test_flip_average_runs_the_network_again_on_the_mirrored_crops(rng):
    torch.manual_seed(0)
    model = build_model("statrack_tiny").eval()
    calls: list[tuple[torch.Tensor, ...]] = []
    model.register_forward_hook(lambda module, inputs, output: calls.append(tuple(i.clone() for i in inputs)))
    frame = textured_frame(rng, 240, 320)
    plain = SpikingTracker(model, RuntimeConfig(flip_average=False, lost_score=0.0))
    plain.init(frame, (100, 80, 40, 40))
    plain.update(frame)
    assert len(calls) == 1
    calls.clear()
    both = SpikingTracker(model, RuntimeConfig(flip_average=True, lost_score=0.0))
    both.init(frame, (100, 80, 40, 40))
    result = both.update(frame)
    assert len(calls) == 2
    for original, mirror in zip(*calls):
        assert torch.equal(mirror, original.flip(-1))
    assert result.valid and np.isfinite(result.box).all()


def test_evaluation_prices_both_passes_per_frame(tmp_path):
    from training.datasets.benchmarks import synthetic_sequences
    from training.evaluate import TrackerSpec, run_sequence

    seq = synthetic_sequences([5], 6)[0]
    records = {}
    for post in ("damped", "damped-flip"):
        torch.manual_seed(0)  # the same fresh weights for both
        records[post] = run_sequence(TrackerSpec("statrack_tiny", postprocess=post), seq, tmp_path / post)
    assert records["damped"]["network_passes_per_frame"] == 1.0
    assert records["damped-flip"]["network_passes_per_frame"] == 2.0
    # the same weights on mirror images fire alike, so a frame costs about twice as much
    assert 1.6 < records["damped-flip"]["energy_mj"] / records["damped"]["energy_mj"] < 2.4
