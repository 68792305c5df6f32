"""Speed of `SpikingTracker.update` on the reference (integer mode, optionally spike mode) and
on the fast paths, side by side, with each fast path's boxes compared with the reference's.

Every run of one model is in the same process on the same frames, so their ratios are
meaningful even on a noisy shared machine; figures are medians after warm-up. What is timed by
default, and the estimate printed before starting, are in tracker/bench_plan.py.
"""

from __future__ import annotations

import logging
import os
import platform
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .base import iou
from .bench_plan import (DEFAULT_MODES, FAST_PATHS, MEMORY_FRAMES, MODE_SAMPLES, BenchRun, check_passes,
                         estimate_seconds, format_duration, has_native_bf16, plan_runs, run_passes, total_passes)
from .grid import GridError, snap_to_grid_
from .model import STATrack, build_model
from .paths import POSTPROCESS
from .runtime import RuntimeConfig, SpikingTracker, runtime_for_path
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


def cpu_flags() -> set[str]:
    """The CPU's feature flags (/proc/cpuinfo), empty where they cannot be read."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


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


def time_tracker(tracker: SpikingTracker, frames: list[np.ndarray], box: tuple, warmup: int,
                 inputs: list | None = None, outputs: list | None = None,
                 step: Callable[[], None] | None = None) -> tuple[dict[str, float], list[tuple[float, ...]]]:
    """Timing figures of `update` after `warmup` frames (with peak memory), and every box returned.
    If `inputs` / `outputs` are lists, the network inputs / output maps of every update are
    appended to them (the reference's maps come from its own timed run, not from a second pass
    over the same crops). `step` is called after every network pass (a progress bar).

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
        if outputs is not None:
            outputs.append(tracker.last_output)
        if step is not None:
            step()
    with PeakRss() as rss:
        tracker.init(frames[0], box)
        for frame in frames[1:1 + MEMORY_FRAMES]:
            tracker.update(frame)
            if step is not None:
                step()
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


def open_loop_difference(tracker: SpikingTracker, reference: list[tuple], inputs: list[tuple],
                         step: Callable[[], None] | None = None) -> dict[str, float]:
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
            if step is not None:
                step()
    arr = np.asarray(ious)
    return {"max_score_diff_vs_reference": max_diff, "open_loop_mean_iou_vs_reference": float(arr.mean()),
            "open_loop_min_iou_vs_reference": float(arr.min())}


# mean IoU against the reference at or above this, and no frame below MIN_FRAME_IOU: "exact"
EXACT_MEAN_IOU, EXACT_MIN_IOU = 0.99, 0.9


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


def mode_difference(model: STATrack, seed: int, samples: int = MODE_SAMPLES,
                    spikes: bool = True) -> tuple[float | None, float]:
    """(max |integer - spikes| over score, size and offset maps, mean firing rate) on random crops.
    With `spikes` False only the firing rate, from one integer-mode pass (spike mode costs ~3x
    and is compared only when it is timed): the difference is then None."""
    gen = torch.Generator().manual_seed(seed)
    t = model.config.template_size
    diff = 0.0
    with torch.inference_mode(), FiringRateProbe(model) as probe:
        for _ in range(samples if spikes else 1):
            z0, z1, x = (torch.randn(1, 3, s, s, generator=gen) for s in (t, t, 2 * t))
            a = model.set_spike_mode(False)(z0, z1, x)
            if not spikes:
                continue
            b = model.set_spike_mode(True)(z0, z1, x)
            for name in ("score", "size", "offset"):
                diff = max(diff, float((getattr(a, name) - getattr(b, name)).abs().max()))
    model.set_spike_mode(False)
    rates = list(probe.rates().values())
    return (diff if spikes else None), float(np.mean(rates))


def reference_frame_seconds(model: STATrack, frames: list[np.ndarray], box: tuple) -> float:
    """Seconds per `update` of the reference in integer mode: one untimed frame, then the mean of
    two. The estimate before a benchmark scales every run from this."""
    tracker = bench_tracker(model, "integer")
    tracker.init(frames[0], box)
    probe = [frames[i % len(frames)] for i in range(1, 4)]  # a one-frame benchmark has two frames
    tracker.update(probe[0])
    started = time.perf_counter()
    for frame in probe[1:]:
        tracker.update(frame)
    return (time.perf_counter() - started) / 2


def _load(name: str, checkpoint: str | None, seed: int) -> tuple[str, STATrack, str]:
    """(name, model, what its weights are) of one benchmarked model."""
    torch.manual_seed(seed)
    if checkpoint:
        from .checkpoint import load_checkpoint

        model, _ = load_checkpoint(checkpoint)
        return model.config.name, model, f"checkpoint {checkpoint}"
    # on the grid, so that the int8 path has the same network as the reference to run
    model = excite_batchnorm(build_model(name), seed + 1).eval()
    snap_to_grid_(model, model.config.spike_levels)
    return name, model, "random on the int8 grid, BatchNorm set to fire (excite_batchnorm)"


def run_benchmark(models: list[str], settings: BenchSettings, modes: tuple[str, ...] = DEFAULT_MODES,
                  checkpoint: str | None = None, progress: bool = True,
                  fast_paths: tuple[str, ...] = FAST_PATHS) -> dict:
    """Per model: each inference mode on the reference path, then each fast path in integer
    mode with its speed ratio and box IoU against the reference integer run.

    Before timing, each model's reference is timed on two frames and the whole run estimated
    from it (tracker/bench_plan.py); with `progress` the estimate is printed first, then a
    progress bar over the network passes and one line per run."""
    frames, box = moving_frames(settings, settings.frames + settings.warmup + 1)
    started = time.perf_counter()
    report: dict = {
        "cpu": cpu_model(), "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
        "torch": torch.__version__, "frames": settings.frames, "warmup": settings.warmup,
        "frame_size": [settings.frame_width, settings.frame_height], "postprocess": "ostrack",
        "modes": list(modes), "paths": ["reference", *fast_paths], "models": {},
    }
    if checkpoint:
        models = [checkpoint]  # one checkpoint, one model; reported under its config's name
    loaded = [_load(name, checkpoint, settings.seed) for name in models]
    reference_s = {name: reference_frame_seconds(model, frames, box) for name, model, _ in loaded}
    runs = plan_runs([name for name, _, _ in loaded], modes, fast_paths)
    native_bf16 = has_native_bf16(cpu_flags())
    estimate = estimate_seconds(runs, reference_s, settings.frames, settings.warmup, modes, native_bf16)
    report["estimate_s"] = estimate
    report["reference_probe_s_per_frame"] = reference_s
    if progress:
        timed = ", ".join(f"{n} {1e3 * t:.0f} ms" for n, t in reference_s.items())
        print(f"estimated time: about {format_duration(estimate)} for {len(runs)} runs (an estimate: the "
              f"reference timed a frame here, {timed}; the other runs scaled from it by typical ratios"
              f"{'' if native_bf16 else ', bf16 emulated on this CPU'})", flush=True)
    passes = total_passes(runs, settings.frames, settings.warmup) + len(loaded) * check_passes(modes)
    bar = tqdm(total=passes, unit="frame", desc="bench", disable=not progress, dynamic_ncols=True)
    say = bar.write if progress else (lambda line: None)
    try:
        for name, model, weights in loaded:
            report["models"][name] = _bench_model(name, model, weights, settings, frames, box,
                                                  [r for r in runs if r.model == name], modes, bar, say)
    finally:
        bar.close()
    report["wall_s"] = time.perf_counter() - started
    return report


def _bench_model(name: str, model: STATrack, weights: str, settings: BenchSettings, frames: list[np.ndarray],
                 box: tuple, runs: list[BenchRun], modes: tuple[str, ...], bar: tqdm,
                 say: Callable[[str], None]) -> dict:
    """The report entry of one model: its runs in order, the best exact path, the mode check.
    `bar` counts network passes; `say` prints one line per run above it."""
    step = bar.update
    entry: dict = {"params": model.num_parameters(), "weights": weights,
                   "input": [model.config.template_size, model.config.search_size]}
    reference_boxes, reference_maps, inputs = None, [], []
    for run in runs:
        bar.set_description(f"{name} {run.label}")
        if run.path == "reference":
            log.info("timing %s in %s mode", name, run.mode)
            tracker = bench_tracker(model, run.mode)
            outputs: list = []
            entry[run.mode], boxes = time_tracker(tracker, frames, box, settings.warmup,
                                                  inputs if run.mode == "integer" else None,
                                                  outputs if run.mode == "integer" else None, step)
            if run.mode == "integer":
                reference_boxes = boxes
                reference_maps = [(out.score, _crop_box(tracker, out)) for out in outputs]
            figures = entry[run.mode]
            say(f"  {name:12s} {run.mode:10s} {figures['fps']:7.2f} FPS  p99 {figures['p99_ms']:8.1f} ms")
            continue
        entry.setdefault("paths", {})
        try:
            tracker = bench_tracker(model, "integer", run.path)
        except GridError as exc:  # a float checkpoint has no int8 path: say so, time the rest
            entry["paths"][run.path] = {"skipped": str(exc)}
            say(f"  {name:12s} {run.path:10s} skipped: {exc}")
            bar.update(run_passes(run, settings.frames, settings.warmup))
            continue
        figures, boxes = time_tracker(tracker, frames, box, settings.warmup, step=step)
        ious = np.array([iou(a, b) for a, b in zip(boxes, reference_boxes)])
        figures.update(speed_ratio_vs_reference=figures["fps"] / entry["integer"]["fps"],
                       mean_iou_vs_reference=float(ious.mean()), min_iou_vs_reference=float(ious.min()),
                       **open_loop_difference(tracker, reference_maps, inputs, step))
        entry["paths"][run.path] = figures
        say(f"  {name:12s} {run.path:10s} {figures['fps']:7.2f} FPS  p99 {figures['p99_ms']:8.1f} ms  "
                  f"x{figures['speed_ratio_vs_reference']:.2f}  IoU vs reference "
                  f"{figures['mean_iou_vs_reference']:.3f} (min {figures['min_iou_vs_reference']:.3f}), "
                  f"same crops {figures['open_loop_mean_iou_vs_reference']:.3f} "
                  f"(min {figures['open_loop_min_iou_vs_reference']:.3f}, "
                  f"score diff {figures['max_score_diff_vs_reference']:.1e})  "
                  f"peak RSS {figures['peak_rss_mib']:.0f} MiB")
    if "integer" in entry:
        entry["best"] = best_path(entry)
    if "integer" in entry and "spikes" in entry:
        entry["spikes_over_integer_time"] = entry["integer"]["fps"] / entry["spikes"]["fps"]
    bar.set_description(f"{name} mode check")
    diff, rate = mode_difference(model, settings.seed, spikes="spikes" in modes)
    bar.update(check_passes(modes))
    entry["max_abs_diff_integer_vs_spikes"] = diff
    entry["mean_firing_rate"] = rate
    return entry
