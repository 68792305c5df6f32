"""`SpikingTracker`: the per-video STATrack tracker (OSTrack inference protocol + the paper's
two-slot template list).

Each frame: crop the search region at factor 4 around the previous box, run the network,
multiply the score map by a Hanning window, take the argmax, map the box back to the frame
and clip it. Slot 1 holds the initial template for the whole video; slot 2 is replaced every
`update_interval` frames by a crop at the predicted box when the score exceeds
`update_threshold` (paper §3.5: T_u = 25, tau = 0.7) and the box still overlaps the box it was
searched around (`update_min_iou`): a one-frame jump to a look-alike must not become a template.

Beyond OSTrack, by default (`RuntimeConfig.size_lr`, `lost_score`): the box size is damped by
score and a box scored below `lost_score` is not taken, because a small model's one bad frame
otherwise becomes the next frame's search region. `RuntimeConfig()` is the one default that
`statrack fly` flies and `statrack eval` measures (tracker.paths.DEFAULT_POSTPROCESS and
DEFAULT_PATH). `update_near` lets a caller that predicts
the target (the companion's box filter) say where to search.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from .base import TrackerInputError, TrackResult, clip_box, iou, validate_box, validate_frame
from .crops import CropWindow, crop, crop_window
from .head import decode_boxes
from .model import STATrack
from .paths import COMPUTE_PATHS, DEFAULT_PATH, DEFAULT_POSTPROCESS, PATHS, POSTPROCESS

log = logging.getLogger(__name__)

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)

SpikeMode = Literal["integer", "spikes"]
ComputePath = Literal["reference", "fast-fp32", "fast-bf16", "compiled-fp32", "compiled-bf16", "int8",
                      "compiled-int8", "auto"]
Backend = Literal["torch", "onnxruntime", "onnxruntime-int8"]


@dataclass(frozen=True)
class RuntimeConfig:
    search_factor: float = 4.0
    template_factor: float = 2.0
    update_interval: int = 25
    update_threshold: float = 0.7
    # The paper's rule takes any confident box as the new template. A small model can answer one
    # frame, confidently, on a look-alike beside the target; with that crop in slot 2 the
    # look-alike matches as well as the target and the track goes over to it for good (the demo
    # mission's second crossing, 3 update phases in 25). So slot 2 is refreshed only from a box
    # whose IoU with the box it searched around (the previous answer, or the caller's
    # prediction in update_near) is at least this: the target moves a few pixels per frame, a
    # switch moves a box width. 0 is the paper's rule.
    update_min_iou: float = 0.5
    hanning_window: bool = True
    clip_margin: float = 10.0
    mode: SpikeMode = "integer"
    # reference: the model as trained. fast-fp32: BatchNorm folded, channels-last (tracker/fast.py).
    # fast-bf16: the same with bf16 compute (spike counts are exact in bf16; weights are rounded).
    # compiled-*: the fast model through torch.compile (inductor fuses each neuron's clamp, round
    # and scale and the residual adds into single passes; the convs stay oneDNN calls), so
    # compiled-fp32 gives bit-for-bit the maps of fast-fp32. It compiles when the tracker is built.
    # int8: the spike-fed convs as oneDNN int8 convs (tracker/int8.py), those whose BatchNorm feeds
    # only a neuron writing its uint8 counts directly (tracker/spike_thresholds.py); needs a
    # checkpoint on the int8 grid (tracker/grid.py) and is then bit for bit the reference; compiled-int8 is it
    # through torch.compile (BatchNorm and sigmoid kept as ATen calls). auto (the default): int8
    # where the model is on the grid, else reference (resolved when the tracker is built), so the
    # boxes are the reference's either way; on another backend than torch it means reference.
    path: ComputePath = DEFAULT_PATH  # type: ignore[assignment]
    # torch, or onnxruntime on the ONNX export of the integer-mode network (tracker/onnx_backend.py)
    backend: Backend = "torch"
    # Post-processing beyond OSTrack's (which takes the network's box as is, whatever its score):
    # size_lr, when set, moves the size toward the network's by size_lr x score per frame
    # (SiamRPN's rule), so one frame's box grown over two objects or shrunk under an occluder
    # does not become the next search region's scale. Below lost_score the target counts as not
    # found (pytracking's rule): the box stays where it was and the template is left alone.
    # Defaults: tracker.paths.POSTPROCESS[DEFAULT_POSTPROCESS]; POSTPROCESS["ostrack"] turns both off.
    size_lr: float | None = POSTPROCESS[DEFAULT_POSTPROCESS]["size_lr"]  # type: ignore[assignment]
    lost_score: float = POSTPROCESS[DEFAULT_POSTPROCESS]["lost_score"]  # type: ignore[assignment]
    # flip_average runs the network a second time on the mirrored crops (training flips pairs
    # left-right half the time, so both views are in its distribution) and averages the two
    # maps, the mirror's mapped back: a two-view ensemble of one model for twice the network
    # time. Off by default (one pass a frame, as the companion flies); the damped-flip preset
    # turns it on.
    flip_average: bool = POSTPROCESS[DEFAULT_POSTPROCESS]["flip_average"]  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.path == "auto" and self.backend != "torch":  # onnxruntime has one network: the export's
            object.__setattr__(self, "path", "reference")
        if self.size_lr is not None and not 0.0 < self.size_lr <= 1.0:
            raise ValueError(f"size_lr must be in (0, 1] or None, got {self.size_lr}")
        if not 0.0 <= self.lost_score < 1.0:
            raise ValueError(f"lost_score must be in [0, 1), got {self.lost_score}")
        if self.path not in COMPUTE_PATHS + ("auto",):
            raise ValueError(f"path must be auto or one of {', '.join(COMPUTE_PATHS)}, got {self.path!r}")
        if self.path in ("int8", "compiled-int8") and self.mode != "integer":
            raise ValueError("the int8 path runs integer mode only (spike mode is the energy-accounting reference)")
        if self.search_factor <= 0 or self.template_factor <= 0:
            raise ValueError("crop factors must be positive")
        if self.update_interval < 1:
            raise ValueError(f"update_interval must be >= 1, got {self.update_interval}")
        if not 0.0 <= self.update_min_iou < 1.0:
            raise ValueError(f"update_min_iou must be in [0, 1), got {self.update_min_iou}")
        if self.mode not in ("integer", "spikes"):
            raise ValueError(f"mode must be 'integer' or 'spikes', got {self.mode!r}")
        if self.backend not in ("torch", "onnxruntime", "onnxruntime-int8"):
            raise ValueError(f"backend must be torch, onnxruntime or onnxruntime-int8, got {self.backend!r}")
        if self.backend != "torch" and (self.path != "reference" or self.mode != "integer"):
            raise ValueError("the onnxruntime backend runs the exported integer-mode network: use path reference, "
                             "mode integer (onnxruntime applies its own graph optimisations)")


def fastest_exact_runtime(**overrides) -> RuntimeConfig:
    """The default runtime (`RuntimeConfig(**overrides)`, path `auto`): the fastest path whose
    boxes match the fp32 reference. Kept for callers that name the choice.

    On float weights every fast path drifts from the reference (demo model v2 over 300 frames:
    mean IoU 0.84-0.85), because a spike count that flips at a rounding boundary propagates
    through 116 neuron layers; on a grid checkpoint the int8 path is bit for bit the reference
    (`statrack bench tracker`). So auto resolves, per model, to int8 on the grid and to the
    reference otherwise; compiled-fp32 and onnxruntime stay explicit choices (`--path`)."""
    return RuntimeConfig(**{"path": "auto", **overrides})


def runtime_from_options(path: str = DEFAULT_PATH, postprocess: str = DEFAULT_POSTPROCESS,
                         mode: str = "integer") -> RuntimeConfig:
    """The runtime a command builds from its --path, --postprocess and --mode words. fly, eval
    and the rest build theirs here, so that their defaults are `RuntimeConfig()`'s and stay so.
    Raises ValueError for an unknown word or a combination that cannot run."""
    if postprocess not in POSTPROCESS:
        raise ValueError(f"unknown post-processing {postprocess!r}; choose one of {', '.join(POSTPROCESS)}")
    return runtime_for_path(path, RuntimeConfig(mode=mode, **POSTPROCESS[postprocess]))  # type: ignore[arg-type]


def resolve_path(model: STATrack, path: str, mode: str = "integer", device: str | torch.device = "cpu") -> str:
    """`auto` -> int8 when `model` is on the int8 grid, runs in integer mode on the CPU and this
    torch has the int8 ops; else reference. Any other path is returned as is."""
    if path != "auto":
        return path
    from .grid import is_on_grid
    from .int8 import int8_available

    usable = mode == "integer" and torch.device(device).type == "cpu" and int8_available()
    return "int8" if usable and is_on_grid(model, model.config.spike_levels) else "reference"


def runtime_for_path(path: str, base: RuntimeConfig | None = None) -> RuntimeConfig:
    """`base` (default settings if None) run on the path a user named: one of PATHS, or `auto` for
    `fastest_exact_runtime()`. Raises ValueError for an unknown word or a combination that cannot run."""
    base = base or RuntimeConfig()
    if path == "auto":
        return replace(base, backend="torch", path="auto")
    if path not in PATHS:
        raise ValueError(f"unknown compute path {path!r}; choose auto or one of {', '.join(PATHS)}")
    if path.startswith("onnxruntime"):
        return replace(base, backend=path, path="reference")
    return replace(base, backend="torch", path=path)


def describe_runtime(config: RuntimeConfig) -> str:
    """One line for start-up logs: which network, path and precision runs."""
    if config.backend != "torch":
        precision = "int8 weights, dynamic uint8 activations" if config.backend.endswith("int8") else "fp32"
        return f"{config.mode} mode on onnxruntime (ONNX export, {precision}); {describe_postprocess(config)}"
    precision = {"reference": "fp32 as trained", "fast-fp32": "fp32, BatchNorm folded, channels-last",
                 "fast-bf16": "bf16 compute, BatchNorm folded, channels-last",
                 "compiled-fp32": "fp32, BatchNorm folded, channels-last, torch.compile",
                 "compiled-bf16": "bf16 compute, BatchNorm folded, channels-last, torch.compile",
                 "int8": "int8 spike-fed convs on the weight grid (oneDNN, exact), BatchNorm and neuron fused "
                         "into count-writing convs where they feed a neuron only, fp32 elsewhere, channels-last",
                 "compiled-int8": "int8 spike-fed convs on the weight grid (oneDNN, exact), BatchNorm and neuron "
                                  "fused into count-writing convs where they feed a neuron only, fp32 elsewhere, "
                                  "channels-last, torch.compile",
                 "auto": "int8 on a grid checkpoint, else fp32 as trained"}[config.path]
    return f"{config.mode} mode on torch, {config.path} path ({precision}); {describe_postprocess(config)}"


def describe_postprocess(config: RuntimeConfig) -> str:
    """The box post-processing in words, for start-up logs."""
    size = "network size as is" if config.size_lr is None else f"size damped by {config.size_lr:g} x score"
    held = f"box held below score {config.lost_score:g}" if config.lost_score > 0 else "never held"
    mirror = ", maps averaged with the mirrored crops'" if config.flip_average else ""
    return f"{size}, {held}{mirror}"


def average_with_mirror(out, mirrored) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(score, size, offset) maps averaged with those of the left-right mirrored crops.

    Cell c of the maps stands for position c on the feature grid (the training heatmap peaks at
    round(centre x F), decode_boxes reads (c + offset) / F), so a centre at c + o is at
    (F - c) - o in the mirror: the mirror's column F - c pairs with column c, not F - 1 - c, and
    its x offsets read negated. Column 0 has no partner on the grid (position F) and keeps the
    original's values. Pairing F - 1 - c instead puts the two peaks a cell apart (97 of 100
    peaks on seeds 6000-6009) and costs 13 AUC points on held-out seeds."""
    def paired(original: torch.Tensor, mirror: torch.Tensor) -> torch.Tensor:
        back = mirror.float().flip(-1)  # back[..., j] is the mirror's column F - 1 - j, paired with j + 1
        return torch.cat([original[..., :1], (original[..., 1:] + back[..., :-1]) / 2], dim=-1)

    mirror_offset = torch.cat([-mirrored.offset[:, :1], mirrored.offset[:, 1:]], dim=1)
    return paired(out.score, mirrored.score), paired(out.size, mirrored.size), paired(out.offset, mirror_offset)


def hann2d(size: int) -> np.ndarray:
    """OSTrack's centred Hann window: w[k] = 0.5 (1 - cos(2 pi k / (size + 1))), k = 1..size."""
    k = np.arange(1, size + 1, dtype=np.float64)
    w = 0.5 * (1.0 - np.cos(2.0 * np.pi * k / (size + 1)))
    return np.outer(w, w)


def to_tensor(crop_rgb: np.ndarray, device: torch.device) -> torch.Tensor:
    """[S, S, 3] uint8 RGB -> [1, 3, S, S] float32, ImageNet-normalised."""
    arr = (crop_rgb.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(arr.transpose(2, 0, 1).copy()).unsqueeze(0).to(device)


class SpikingTracker:
    """STATrack behind the `Tracker` protocol. The device is passed in, never assumed."""

    def __init__(self, model, config: RuntimeConfig | None = None,
                 device: str | torch.device = "cpu", name: str | None = None) -> None:
        """`model`: a STATrack, or an `OnnxNetwork` (onnxruntime backend)."""
        self.config = config or RuntimeConfig()
        self.device = torch.device(device)
        if self.config.backend != "torch" and self.device.type != "cpu":
            raise ValueError(f"the {self.config.backend} backend runs on the CPU; got device {self.device}")
        model = model.to(self.device).eval()
        if self.config.path == "auto" and isinstance(model, STATrack):
            self.config = replace(self.config, path=resolve_path(model, "auto", self.config.mode, self.device))
        if self.config.backend != "torch" and isinstance(model, STATrack):
            from .onnx_backend import onnx_network_for

            model = onnx_network_for(model, int8=self.config.backend == "onnxruntime-int8")
        elif self.config.path in ("int8", "compiled-int8"):
            from .int8 import prepare_int8

            if self.device.type != "cpu":
                raise ValueError(f"the int8 path runs on the CPU (oneDNN); got device {self.device}")
            model = prepare_int8(model)
        elif self.config.path not in ("reference", "auto"):
            from .fast import prepare_fast

            model = prepare_fast(model)
        model.set_spike_mode(self.config.mode == "spikes")
        self._autocast = self.config.path.endswith("bf16")
        if self.config.path.startswith("compiled"):
            model = self._compiled(model)
        self.model = model
        self.name = name or getattr(model, "name", None) or model.config.name
        log.info("SpikingTracker %s: %s mode, %s path, %s backend, device %s", self.name, self.config.mode,
                 self.config.path, self.config.backend, self.device)
        feat = model.config.search_feat
        self._window = torch.from_numpy(hann2d(feat).astype(np.float32)).to(self.device).view(1, 1, feat, feat)
        self._box: np.ndarray | None = None
        self._template1: torch.Tensor | None = None
        self._template2: torch.Tensor | None = None
        self._frame_index = 0
        self._frame_shape: tuple[int, int] | None = None
        self.last_inputs: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self.last_output = None  # the maps of the last network() call, as it returned them

    def _compiled(self, model: STATrack):
        """torch.compile of `model`, compiled now on zero crops so that no frame pays for it."""
        log.info("compiling %s for the %s path (a minute or so the first time; inductor caches it)",
                 model.config.name, self.config.path)
        compiled = torch.compile(model, dynamic=False)
        t = model.config.template_size
        zeros = [torch.zeros(1, 3, s, s, device=self.device) for s in (t, t, 2 * t)]
        started = time.perf_counter()
        with torch.inference_mode(), torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self._autocast):
            compiled(*zeros)
        log.info("compiled %s for the %s path in %.1f s", model.config.name, self.config.path,
                 time.perf_counter() - started)
        return compiled

    @classmethod
    def from_checkpoint(cls, path: str | Path, config: RuntimeConfig | None = None,
                        device: str | torch.device = "cpu") -> "SpikingTracker":
        from .checkpoint import load_checkpoint

        model, meta = load_checkpoint(path, map_location=device)
        return cls(model, config, device, name=str(meta.get("name", model.config.name)))

    # -- state ---------------------------------------------------------------------------
    @property
    def box(self) -> np.ndarray | None:
        return None if self._box is None else self._box.copy()

    def _crop_tensor(self, frame: np.ndarray, box: np.ndarray, factor: float, size: int) -> tuple[torch.Tensor, CropWindow]:
        window = crop_window(box, factor, size)
        return to_tensor(crop(frame, window), self.device), window

    def network(self, template1: torch.Tensor, template2: torch.Tensor, search: torch.Tensor):
        """The network on crops as `update` runs it (this path's precision), with fp32 maps out.

        Public so that the speed benchmark can feed every path the reference's own crops and
        compare score maps without the track feeding back; `last_inputs` and `last_output` keep
        the crops and maps of the last call, so that it need not run the reference twice."""
        self.last_inputs = (template1, template2, search)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self._autocast):
            out = self.model(template1, template2, search)
            mirrored = (self.model(template1.flip(-1), template2.flip(-1), search.flip(-1))
                        if self.config.flip_average else None)
        out.score, out.size, out.offset = out.score.float(), out.size.float(), out.offset.float()
        if mirrored is not None:
            out.score, out.size, out.offset = average_with_mirror(out, mirrored)
        self.last_output = out
        return out

    def decode(self, out) -> tuple[torch.Tensor, torch.Tensor]:
        """(boxes [1, 4] as crop-normalised cx, cy, w, h; the score map they were picked from,
        Hanning-windowed if configured): the choice `update` makes from the network's maps."""
        score_map = out.score * self._window if self.config.hanning_window else out.score
        return decode_boxes(score_map, out.size, out.offset)[0], score_map

    # -- protocol ------------------------------------------------------------------------
    def init(self, frame: np.ndarray, box: tuple[float, float, float, float]) -> None:
        frame = validate_frame(frame)
        arr = validate_box(box, frame.shape)
        height, width = frame.shape[:2]
        arr = clip_box(arr, width, height, margin=min(self.config.clip_margin, arr[2], arr[3]))
        template, _ = self._crop_tensor(frame, arr, self.config.template_factor, self.model.config.template_size)
        self._template1 = template
        self._template2 = template.clone()
        self._box = arr
        self._frame_index = 0
        self._frame_shape = (height, width)

    def update(self, frame: np.ndarray) -> TrackResult:
        self._check_initialised("update")
        start = time.perf_counter()
        return self._track(validate_frame(frame), start)

    def _check_initialised(self, call: str) -> None:
        if self._box is None or self._template1 is None or self._template2 is None:
            raise TrackerInputError(f"{call}() called before init()")

    def _track(self, frame: np.ndarray, start: float) -> TrackResult:
        """One frame (already validated) searched around `self._box`; `start` times preprocessing."""
        height, width = frame.shape[:2]
        self._frame_index += 1
        search, window = self._crop_tensor(frame, self._box, self.config.search_factor, self.model.config.search_size)
        t_pre = time.perf_counter()
        with torch.inference_mode():
            out = self.network(self._template1, self._template2, search)
            boxes, score_map = self.decode(out)
            # The reported score is the network's own at the chosen cell, not the windowed one.
            raw_score = float(out.score.flatten(1).gather(1, score_map.flatten(1).argmax(1, keepdim=True)))
            finite = bool(torch.isfinite(out.score).all() and torch.isfinite(out.size).all()
                          and torch.isfinite(out.offset).all())
        t_net = time.perf_counter()
        box_norm = boxes[0].cpu().numpy().astype(np.float64)
        if not finite or not np.isfinite(box_norm).all() or not np.isfinite(raw_score):
            log.warning("network output is not finite at frame %d; keeping the previous box", self._frame_index)
            return TrackResult(tuple(float(v) for v in clip_box(self._box, width, height, self.config.clip_margin)),
                               0.0, valid=False, timing_ms=self._timing(start, t_pre, t_net), found=False)
        predicted = clip_box(window.to_frame(box_norm), width, height, self.config.clip_margin)
        score = float(min(max(raw_score, 0.0), 1.0))
        if score < self.config.lost_score:  # not found: keep looking where it was, at its size
            kept = clip_box(self._box, width, height, self.config.clip_margin)
            self._box = kept
            return TrackResult(tuple(float(v) for v in kept), score, valid=True,
                               timing_ms=self._timing(start, t_pre, t_net), found=False)
        if self.config.size_lr is not None:
            predicted = self._damped_size(predicted, score, width, height)
        searched, self._box = self._box, predicted
        if (self._frame_index % self.config.update_interval == 0 and score > self.config.update_threshold
                and iou(predicted, searched) >= self.config.update_min_iou):
            self._template2, _ = self._crop_tensor(frame, predicted, self.config.template_factor,
                                                   self.model.config.template_size)
        return TrackResult(tuple(float(v) for v in predicted), score, valid=True,
                           timing_ms=self._timing(start, t_pre, t_net))

    def _damped_size(self, predicted: np.ndarray, score: float, width: int, height: int) -> np.ndarray:
        """The network's centre with the size moved from the previous one by size_lr x score."""
        lr = min(1.0, self.config.size_lr * score)
        w = (1.0 - lr) * self._box[2] + lr * predicted[2]
        h = (1.0 - lr) * self._box[3] + lr * predicted[3]
        cx, cy = predicted[0] + predicted[2] / 2, predicted[1] + predicted[3] / 2
        return clip_box(np.array([cx - w / 2, cy - h / 2, w, h]), width, height, self.config.clip_margin)

    def update_near(self, frame: np.ndarray, box: tuple[float, float, float, float]) -> TrackResult:
        """`update`, searching around `box` (the caller's prediction of the target) instead of the
        previous answer. The template slots are untouched: only where to look changes."""
        self._check_initialised("update_near")
        start = time.perf_counter()
        frame = validate_frame(frame)
        arr = validate_box(box, frame.shape)
        height, width = frame.shape[:2]
        self._box = clip_box(arr, width, height, margin=min(self.config.clip_margin, arr[2], arr[3]))
        return self._track(frame, start)

    @staticmethod
    def _timing(start: float, t_pre: float, t_net: float) -> dict[str, float]:
        end = time.perf_counter()
        return {"preprocess": (t_pre - start) * 1e3, "network": (t_net - t_pre) * 1e3,
                "postprocess": (end - t_net) * 1e3, "total": (end - start) * 1e3}
