"""The benchmark's exactness figures: every path fed the reference run's own crops, score maps
and decoded boxes compared without the track feeding back."""

import copy

import numpy as np
import torch

from tests.conftest import textured_frame
from tests.test_runtime import steered_model
from tracker.bench import (BenchSettings, _crop_box, bench_tracker, excite_batchnorm, moving_frames,
                           open_loop_difference, time_tracker)
from tracker.model import build_model
from tracker.runtime import RuntimeConfig, SpikingTracker


def _reference_run(model, frames, box):
    reference = SpikingTracker(model, RuntimeConfig())
    inputs: list = []
    time_tracker(reference, frames, box, warmup=0, inputs=inputs)
    with torch.inference_mode():
        maps = []
        for z0, z1, x in inputs:
            out = reference.network(z0, z1, x)
            maps.append((out.score, _crop_box(reference, out)))
    return inputs, maps


def test_folded_path_matches_the_reference_on_the_same_crops():
    torch.manual_seed(0)
    model = excite_batchnorm(build_model("statrack_tiny"), seed=1).eval()
    frames, box = moving_frames(BenchSettings(frame_width=320, frame_height=240), 6)
    inputs, maps = _reference_run(model, frames, box)
    assert len(inputs) == 5 and inputs[0][2].shape == (1, 3, 128, 128)
    figures = open_loop_difference(SpikingTracker(model, RuntimeConfig(path="fast-fp32")), maps, inputs)
    assert figures["max_score_diff_vs_reference"] < 1e-4
    assert figures["open_loop_min_iou_vs_reference"] > 0.99


def test_a_different_network_shows_in_the_score_difference():
    torch.manual_seed(0)
    model = excite_batchnorm(build_model("statrack_tiny"), seed=1).eval()
    frames, box = moving_frames(BenchSettings(frame_width=320, frame_height=240), 4)
    inputs, maps = _reference_run(model, frames, box)
    other = copy.deepcopy(model)
    with torch.no_grad():
        other.head.score_branch[-1].bias.add_(1.0)  # the score logits move by one everywhere
    figures = open_loop_difference(SpikingTracker(other, RuntimeConfig()), maps, inputs)
    assert figures["max_score_diff_vs_reference"] > 1e-3


def test_the_benchmark_compares_the_network_boxes_not_held_ones(rng):
    # A network that scores 0.2 and answers one cell to the right: the default post-processing
    # holds its box (so every path would agree), the benchmark's tracker follows the network.
    model = steered_model(offset_cells=1.0, score=0.2)
    frame = textured_frame(rng, 480, 640)
    held = SpikingTracker(model, RuntimeConfig())
    benched = bench_tracker(model, "integer")
    for tracker in (held, benched):
        tracker.init(frame, (200, 200, 40, 40))
    assert np.allclose(held.update(frame).box, (200, 200, 40, 40), atol=1e-4)
    assert np.allclose(benched.update(frame).box, (220, 200, 40, 40), atol=1e-4)
