"""Speed of `SpikingTracker.update` in integer mode and in binary-spike mode, side by side.

Both modes of one model run in the same process on the same frames, so their ratio is
meaningful even on a noisy shared machine; figures are medians after warm-up.
"""

from __future__ import annotations

import logging
import os
import platform
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import nn

from .base import iou
from .grid import GridError, snap_to_grid_
from .model import STATrack, build_model
from .paths import POSTPROCESS
from .runtime import PATHS, RuntimeConfig, SpikingTracker, runtime_for_path
from .spiking import FiringRateProbe

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BenchSettings:
    frames: int = 30
    warmup: int = 5
    frame_width: int = 640
    frame_height: int = 480
    seed: int = 0


def moving_frames(settings: BenchSettings, count: int) -> tuple[list[np.ndarray], tuple[float, float, float, float]]:
    """A textured frame panned one step per frame, and the initial box at its centre."""
    rng = np.random.default_rng(settings.seed)
    h, w = settings.frame_height, settings.frame_width
    base = rng.integers(0, 256, size=(h // 8 + 1, w // 8 + 1, 3), dtype=np.uint8)
    base = cv2.resize(base, (w + 64, h + 64), interpolation=cv2.INTER_CUBIC)
    frames = [np.ascontiguousarray(base[(i % 32):(i % 32) + h, (2 * i % 64):(2 * i % 64) + w]) for i in range(count)]
    box = (w / 2 - 32.0, h / 2 - 32.0, 64.0, 64.0)
    return frames, box


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _rss_mib() -> float:
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


class PeakRss:
    """Highest resident set size of this process while the block runs, sampled every 2 ms.

    Per-path figures come from one process, so they include what earlier paths left allocated;
    `delta` (peak minus the RSS at entry) is the part this path added."""

    def __init__(self) -> None:
        self.start = self.peak = float("nan")
        self._stop = threading.Event()

    def __enter__(self) -> "PeakRss":
        self.start = self.peak = _rss_mib()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.002):
            self.peak = max(self.peak, _rss_mib())

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss_mib())


MEMORY_FRAMES = 8  # frames of the separate pass that samples peak memory


def time_tracker(tracker: SpikingTracker, frames: list[np.ndarray], box: tuple, warmup: int,
                 inputs: list | None = None) -> tuple[dict[str, float], list[tuple[float, ...]]]:
    """Timing figures of `update` after `warmup` frames (with peak memory), and every box returned.
    If `inputs` is a list, the network inputs of every update are appended to it.

    Peak memory is sampled in a second, untimed pass over the first frames: the sampling
    thread wakes every 2 ms and, on two cores, measured 10% slower frames when it ran during
    the timed pass. Every frame allocates the same, so a short pass finds the same peak."""
    times, boxes = [], []
    tracker.init(frames[0], box)
    for i, frame in enumerate(frames[1:]):
        t0 = time.perf_counter()
        result = tracker.update(frame)
        if i >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
        boxes.append(result.box)
        if inputs is not None:
            inputs.append(tracker.last_inputs)
    with PeakRss() as rss:
        tracker.init(frames[0], box)
        for frame in frames[1:1 + MEMORY_FRAMES]:
            tracker.update(frame)
    arr = np.asarray(times)
    return ({"fps": float(1e3 / np.median(arr)), "median_ms": float(np.median(arr)),
             "p99_ms": float(np.percentile(arr, 99)), "frames_timed": int(arr.size),
             "peak_rss_mib": rss.peak, "rss_delta_mib": rss.peak - rss.start}, boxes)


# Exactness is judged on the network's own boxes: with the default post-processing a clip the
# model scores low on holds the initial box in every path, and identical held boxes would
# report a difference of zero whatever the network did.
EXACTNESS_POSTPROCESS = POSTPROCESS["ostrack"]


def bench_tracker(model: STATrack, mode: str, path: str = "reference") -> SpikingTracker:
    """A tracker for the benchmark: `path` in `mode`, boxes as the network gives them."""
    return SpikingTracker(model, runtime_for_path(path, RuntimeConfig(mode=mode, **EXACTNESS_POSTPROCESS)))


def _crop_box(tracker: SpikingTracker, out) -> tuple[float, float, float, float]:
    """The box `update` would decode from these maps, as (x, y, w, h) in crop-normalised units."""
    cx, cy, w, h = (float(v) for v in tracker.decode(out)[0][0])
    return cx - w / 2, cy - h / 2, w, h


def open_loop_difference(tracker: SpikingTracker, reference: list[tuple], inputs: list[tuple]) -> dict[str, float]:
    """Each path fed the reference run's own crops, so nothing feeds back: the largest score-map
    difference to the reference and the IoU of the boxes decoded from the two maps.

    `reference` holds (score map, crop box) of the reference network for each input. Closed-loop
    IoU (each path tracking on its own) can drift from one flipped spike count; this figure says
    how far the network itself is from the reference."""
    max_diff, ious = 0.0, []
    with torch.inference_mode():
        for (ref_score, ref_box), (z0, z1, x) in zip(reference, inputs):
            out = tracker.network(z0, z1, x)
            max_diff = max(max_diff, float((out.score - ref_score).abs().max()))
            ious.append(iou(_crop_box(tracker, out), ref_box))
    arr = np.asarray(ious)
    return {"max_score_diff_vs_reference": max_diff, "open_loop_mean_iou_vs_reference": float(arr.mean()),
            "open_loop_min_iou_vs_reference": float(arr.min())}


# mean IoU against the reference at or above this, and no frame below MIN_FRAME_IOU: "exact"
EXACT_MEAN_IOU, EXACT_MIN_IOU = 0.99, 0.9


FAST_PATHS = tuple(p for p in PATHS if p != "reference")  # timed against the reference in integer mode


def best_path(entry: dict) -> dict:
    """The fastest path whose boxes stay exact to the reference (the reference itself counts)."""
    best = {"path": "reference", "fps": entry["integer"]["fps"], "mean_iou_vs_reference": 1.0}
    for path, figures in entry.get("paths", {}).items():
        if "skipped" in figures:
            continue
        exact = figures["mean_iou_vs_reference"] >= EXACT_MEAN_IOU and figures["min_iou_vs_reference"] >= EXACT_MIN_IOU
        if exact and figures["fps"] > best["fps"]:
            best = {"path": path, "fps": figures["fps"], "mean_iou_vs_reference": figures["mean_iou_vs_reference"]}
    return best


def excite_batchnorm(model: nn.Module, seed: int = 1) -> nn.Module:
    """Random BatchNorm statistics and affine terms that make an untrained network fire.

    With PyTorch's default init STATrack is almost silent (mean firing rate ~0.001), which makes
    any comparison of integer and spike mode vacuous; after this the mean rate is ~0.3, the
    upper end of what trained spiking trackers show (SpikeFET's published per-layer rates run
    0.01-0.3).
    """
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, (nn.BatchNorm1d, nn.BatchNorm2d)):
                c = module.num_features
                module.running_mean.copy_(torch.randn(c, generator=gen) * 0.1)
                module.running_var.copy_(torch.rand(c, generator=gen) * 0.5 + 0.5)
                module.weight.copy_(torch.rand(c, generator=gen) + 0.5)
                module.bias.copy_(torch.randn(c, generator=gen) * 0.5 + 0.5)
    return model


def mode_difference(model: STATrack, seed: int, samples: int = 2) -> tuple[float, float]:
    """(max |integer - spikes| over score, size and offset maps, mean firing rate) on random crops."""
    gen = torch.Generator().manual_seed(seed)
    t = model.config.template_size
    diff = 0.0
    with torch.inference_mode(), FiringRateProbe(model) as probe:
        for _ in range(samples):
            z0, z1, x = (torch.randn(1, 3, s, s, generator=gen) for s in (t, t, 2 * t))
            a = model.set_spike_mode(False)(z0, z1, x)
            b = model.set_spike_mode(True)(z0, z1, x)
            for name in ("score", "size", "offset"):
                diff = max(diff, float((getattr(a, name) - getattr(b, name)).abs().max()))
    model.set_spike_mode(False)
    rates = list(probe.rates().values())
    return diff, float(np.mean(rates))


def run_benchmark(models: list[str], settings: BenchSettings, modes: tuple[str, ...] = ("integer", "spikes"),
                  checkpoint: str | None = None, progress: bool = True,
                  fast_paths: tuple[str, ...] = FAST_PATHS) -> dict:
    """Per model: each inference mode on the reference path, then each fast path in integer
    mode with its speed ratio and box IoU against the reference integer run."""
    frames, box = moving_frames(settings, settings.frames + settings.warmup + 1)
    report: dict = {
        "cpu": cpu_model(), "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
        "torch": torch.__version__, "frames": settings.frames, "warmup": settings.warmup,
        "frame_size": [settings.frame_width, settings.frame_height], "postprocess": "ostrack", "models": {},
    }
    if checkpoint:
        models = [checkpoint]  # one checkpoint, one model; reported under its config's name
    for name in models:
        torch.manual_seed(settings.seed)
        if checkpoint:
            from .checkpoint import load_checkpoint

            model, _ = load_checkpoint(checkpoint)
            weights, name = f"checkpoint {checkpoint}", model.config.name
        else:
            # on the grid, so that the int8 path has the same network as the reference to run
            model = excite_batchnorm(build_model(name), settings.seed + 1).eval()
            snap_to_grid_(model, model.config.spike_levels)
            weights = "random on the int8 grid, BatchNorm set to fire (excite_batchnorm)"
        entry: dict = {"params": model.num_parameters(), "weights": weights,
                       "input": [model.config.template_size, model.config.search_size]}
        reference_boxes, reference_maps, inputs = None, [], []
        for mode in modes:
            log.info("timing %s in %s mode", name, mode)
            tracker = bench_tracker(model, mode)
            entry[mode], boxes = time_tracker(tracker, frames, box, settings.warmup,
                                              inputs if mode == "integer" else None)
            if mode == "integer":
                reference_boxes = boxes
                with torch.inference_mode():
                    for z0, z1, x in inputs:
                        out = tracker.network(z0, z1, x)
                        reference_maps.append((out.score, _crop_box(tracker, out)))
            if progress:
                print(f"  {name:12s} {mode:10s} {entry[mode]['fps']:7.2f} FPS  p99 {entry[mode]['p99_ms']:8.1f} ms",
                      flush=True)
        if reference_boxes is not None and fast_paths:
            entry["paths"] = {}
            for path in fast_paths:
                try:
                    tracker = bench_tracker(model, "integer", path)
                except GridError as exc:  # a float checkpoint has no int8 path: say so, time the rest
                    entry["paths"][path] = {"skipped": str(exc)}
                    if progress:
                        print(f"  {name:12s} {path:10s} skipped: {exc}", flush=True)
                    continue
                figures, boxes = time_tracker(tracker, frames, box, settings.warmup)
                ious = np.array([iou(a, b) for a, b in zip(boxes, reference_boxes)])
                figures.update(speed_ratio_vs_reference=figures["fps"] / entry["integer"]["fps"],
                               mean_iou_vs_reference=float(ious.mean()), min_iou_vs_reference=float(ious.min()),
                               **open_loop_difference(tracker, reference_maps, inputs))
                entry["paths"][path] = figures
                if progress:
                    print(f"  {name:12s} {path:10s} {figures['fps']:7.2f} FPS  p99 {figures['p99_ms']:8.1f} ms  "
                          f"x{figures['speed_ratio_vs_reference']:.2f}  IoU vs reference "
                          f"{figures['mean_iou_vs_reference']:.3f} (min {figures['min_iou_vs_reference']:.3f}), "
                          f"same crops {figures['open_loop_mean_iou_vs_reference']:.3f} "
                          f"(min {figures['open_loop_min_iou_vs_reference']:.3f}, "
                          f"score diff {figures['max_score_diff_vs_reference']:.1e})  "
                          f"peak RSS {figures['peak_rss_mib']:.0f} MiB",
                          flush=True)
        if "integer" in entry:
            entry["best"] = best_path(entry)
        if "integer" in entry and "spikes" in entry:
            entry["spikes_over_integer_time"] = entry["integer"]["fps"] / entry["spikes"]["fps"]
        diff, rate = mode_difference(model, settings.seed)
        entry["max_abs_diff_integer_vs_spikes"] = diff
        entry["mean_firing_rate"] = rate
        report["models"][name] = entry
    return report
