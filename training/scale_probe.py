"""Scale probe: how much of the search crop's scale leaks into the size the network reports.

At run time the search crop is `search_factor` times the previous box. A size head that
measures the target reports the same box whatever the previous box was; one that partly
assumes the target fills a fixed share of the crop reports a box that follows a wrong previous
size, and the error compounds frame by frame (the boxes that grow over boat5's wake, or lose
their aspect on a queue of cars). Success and precision only show the end of that drift; the
probe measures its cause on its own.

Each probed frame is searched around the true centre at the true size scaled by s, once per s,
and the network's own box (no post-processing, no template update) is compared with the truth:
the log size error per s, and the least-squares slope of that error against log s, the
*follow*: 0 for a head that measures, 1 for one that copies the crop.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tracker.base import iou, valid_boxes
from tracker.runtime import RuntimeConfig, SpikingTracker

from .datasets.benchmarks import BenchmarkSequence
from .evaluate import first_valid_frame

DEFAULT_SCALES = (0.7, 0.85, 1.0, 1.2, 1.4)
# Larger than any probe's number of searches, so the template slots stay those of init.
_NO_TEMPLATE_UPDATE = 1 << 30


def raw_runtime(base: RuntimeConfig | None = None) -> RuntimeConfig:
    """`base` with the network's box taken as is and the template never updated: what the probe
    needs, since damping or holding the box would hide the head's own size."""
    return replace(base or RuntimeConfig(), size_lr=None, lost_score=0.0, update_interval=_NO_TEMPLATE_UPDATE)


@dataclass(frozen=True)
class ScaleProbeRow:
    """The samples searched at one scale of the true box."""

    scale: float
    samples: int
    size_error: float  # mean log(predicted size / true size), size = sqrt(w h)
    size_error_q25: float
    size_error_q75: float
    aspect_error: float  # mean |log(predicted w/h / true w/h)|
    centre_error: float  # median distance of the centres / true size
    iou: float  # mean


@dataclass(frozen=True)
class ScaleProbeResult:
    rows: list[ScaleProbeRow]
    follow: float  # slope of the size error against log(scale): 0 measures, 1 copies the crop
    sequences: int
    skipped: int  # searches left out: scaled box not inside the frame, or network output not finite

    def row(self, scale: float) -> ScaleProbeRow:
        for r in self.rows:
            if math.isclose(r.scale, scale):
                return r
        raise KeyError(f"no row for scale {scale}")

    def to_dict(self) -> dict:
        return {"follow": self.follow, "sequences": self.sequences, "skipped": self.skipped,
                "rows": [asdict(r) for r in self.rows]}


def scaled_box(truth: np.ndarray, scale: float) -> np.ndarray:
    """The true box scaled by `scale` about its centre (x, y, w, h)."""
    x, y, w, h = (float(v) for v in truth)
    cx, cy = x + w / 2, y + h / 2
    return np.array([cx - scale * w / 2, cy - scale * h / 2, scale * w, scale * h])


def _inside(box: np.ndarray, width: int, height: int) -> bool:
    x, y, w, h = box
    return x >= 0 and y >= 0 and x + w <= width and y + h <= height


def _errors(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float, float, float]:
    """(log size error, |log aspect error|, centre error in true sizes, IoU)."""
    px, py, pw, ph = pred
    tx, ty, tw, th = truth
    size = math.sqrt(tw * th)
    centre = math.hypot(px + pw / 2 - tx - tw / 2, py + ph / 2 - ty - th / 2) / size
    return (0.5 * math.log(pw * ph / (tw * th)), abs(math.log((pw / ph) / (tw / th))), centre, iou(pred, truth))


def follow_slope(log_scales: np.ndarray, size_errors: np.ndarray) -> float:
    """Least-squares slope of the size error on log(scale); NaN with fewer than two scales."""
    x = np.asarray(log_scales, dtype=np.float64)
    y = np.asarray(size_errors, dtype=np.float64)
    spread = x - x.mean()
    denominator = float((spread ** 2).sum())
    return float((spread * (y - y.mean())).sum() / denominator) if denominator > 0 else float("nan")


def probe_scales(tracker: SpikingTracker, sequences: list[BenchmarkSequence], scales: tuple[float, ...] = DEFAULT_SCALES,
                 progress: bool = False) -> ScaleProbeResult:
    """Initialise on each sequence's first annotated frame, then search every later annotated
    frame once per scale. `tracker` must run `raw_runtime()`; its state is overwritten."""
    config = tracker.config
    if config.size_lr is not None or config.lost_score > 0 or config.update_interval < _NO_TEMPLATE_UPDATE:
        raise ValueError("the scale probe needs the network's own box: build the tracker with "
                         "training.scale_probe.raw_runtime()")
    if not scales or any(not (s > 0 and math.isfinite(s)) for s in scales):
        raise ValueError(f"scales must be positive numbers, got {scales}")
    if not sequences:
        raise ValueError("no sequences to probe")
    samples: dict[float, list[tuple[float, float, float, float]]] = {s: [] for s in scales}
    skipped = 0
    for seq in tqdm(sequences, desc="scale probe", unit="seq", disable=not progress):
        gt = seq.ground_truth
        start = first_valid_frame(gt)
        tracker.init(seq.frame(start), tuple(gt[start]))
        valid = valid_boxes(gt)
        for i in range(start + 1, len(seq)):
            if not valid[i]:
                continue
            frame = seq.frame(i)
            height, width = frame.shape[:2]
            for s in scales:
                box = scaled_box(gt[i], s)
                if not _inside(box, width, height):
                    skipped += 1
                    continue
                result = tracker.update_near(frame, tuple(box))
                if not result.valid:
                    skipped += 1
                    continue
                samples[s].append(_errors(np.asarray(result.box, dtype=np.float64), gt[i]))
    arrays = {s: np.asarray(samples[s], dtype=np.float64).reshape(-1, 4) for s in scales}
    rows = [ScaleProbeRow(scale=float(s), samples=len(arr), size_error=float(arr[:, 0].mean()),
                          size_error_q25=float(np.percentile(arr[:, 0], 25)),
                          size_error_q75=float(np.percentile(arr[:, 0], 75)),
                          aspect_error=float(arr[:, 1].mean()), centre_error=float(np.median(arr[:, 2])),
                          iou=float(arr[:, 3].mean()))
            for s, arr in arrays.items() if len(arr)]
    if not rows:
        raise ValueError("no search could be probed: every scaled box left the frame")
    log_scales = np.concatenate([np.full(len(arr), math.log(s)) for s, arr in arrays.items()])
    errors = np.concatenate([arr[:, 0] for arr in arrays.values()])
    return ScaleProbeResult(rows, follow_slope(log_scales, errors), len(sequences), skipped)


def scale_probe_plot(result: ScaleProbeResult, title: str, path: Path) -> Path:
    """Size error by the previous box's scale, between the two lines that frame it: 0 (the head
    measures the target) and log(scale) (the head copies the crop)."""
    from .plots import plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    scales = np.array([r.scale for r in result.rows])
    mean = np.array([r.size_error for r in result.rows])
    ax.fill_between(scales, [r.size_error_q25 for r in result.rows], [r.size_error_q75 for r in result.rows],
                    alpha=0.25, label="interquartile range")
    ax.plot(scales, mean, marker="o", linewidth=2, label=f"mean (follow {result.follow:.2f})")
    grid = np.linspace(scales.min(), scales.max(), 50)
    ax.plot(grid, np.zeros_like(grid), color="green", linestyle=":", label="measures the target (0)")
    ax.plot(grid, np.log(grid), color="red", linestyle=":", label="copies the crop (log scale)")
    ax.set(title=f"Scale probe - {title}", xlabel="previous box / true box", ylabel="log(size / true size)",
           xscale="log")
    ax.set_xticks(scales, labels=[f"{v:g}" for v in scales])
    ax.minorticks_off()
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
