"""`statrack demo`: track a generated clip with the shipped model, OpenCV MIL beside it, and write
a report and an overlay video (H.264 MP4, which a browser plays).

A look at the tracker alone, with no simulator and no MAVLink; `make run` flies the whole
follow-target mission (`statrack fly --sim`). The default model, `demo`, is the trained
checkpoint this project ships (tracker/weights/statrack_demo.pt), resolved as `statrack fly
--tracker demo` resolves it. A named model (statrack, statrack_s, ...) without --checkpoint has
random weights: then the point is the pipeline (crops, spiking network, decoding, template
update, energy, timing), not accuracy, and the report says so.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .common import build_tracker, emit_json

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="track a generated clip with STATrack and OpenCV MIL; write report and video")
    p.add_argument("--model",
                   help="demo (the shipped trained model, default), a checkpoint or .onnx file, or a named model "
                        "with random weights (statrack, statrack_s, ...)")
    p.add_argument("--checkpoint", help="checkpoint file")
    p.add_argument("--frames", type=int, default=60, help="clip length")
    p.add_argument("--seed", type=int, default=0, help="clip seed, and weight seed of a named model")
    p.add_argument("--mode", choices=["integer", "spikes"], default="integer")
    p.add_argument("--baseline", default="opencv-mil", help="comparison tracker, or 'none'")
    p.add_argument("--out", default="runs/demo", help="output folder for report.json and overlay.mp4")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import torch  # here, not at import: every statrack command (sim too) imports this module

    from companion.video_file import VideoError, write_mp4
    from tracker.base import iou
    from tracker.energy import EnergyMeter
    from tracker.factory import DEMO
    from training.datasets.synthetic import make_clip

    args.model = args.model or DEMO  # resolved here: tracker.factory imports torch

    torch.manual_seed(args.seed)
    clip = make_clip(args.seed, frames=max(args.frames, 2))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trackers = [build_tracker(args.model, args.checkpoint, mode=args.mode)]
    if args.baseline != "none":
        trackers.append(build_tracker(args.baseline))
    print(f"clip: seed {args.seed}, {len(clip.frames)} frames {clip.frames[0].shape[1]}x{clip.frames[0].shape[0]}")
    trained = bool(args.checkpoint) or args.model == DEMO or (Path(args.model).is_file()
                                                              and Path(args.model).suffix not in {".yaml", ".yml"})
    results: dict = {}
    boxes: dict[str, list] = {}
    for tracker in trackers:
        tracker.init(clip.frames[0], tuple(clip.boxes[0]))
        per_frame, times = [], []
        measuring = EnergyMeter(tracker.model) if hasattr(tracker, "model") else contextlib.nullcontext()
        with measuring as meter:
            for i in tqdm(range(1, len(clip.frames)), desc=tracker.name, unit="frame"):
                r = tracker.update(clip.frames[i])
                per_frame.append({"frame": i, "box": list(r.box), "score": r.score, "valid": r.valid,
                                  "iou": iou(r.box, clip.boxes[i])})
                times.append(r.timing_ms.get("total", float("nan")))
        ious = np.array([p["iou"] for p in per_frame])
        entry = {"mean_iou": float(ious.mean()), "success_at_0.5": float((ious > 0.5).mean()),
                 "median_ms": float(np.median(times)), "fps": float(1e3 / np.median(times)), "frames": per_frame}
        if meter:
            energy = meter.report()
            entry.update(energy_mj=energy.energy_mj, ann_energy_mj=energy.ann_energy_mj,
                         mean_firing_rate=energy.mean_firing_rate, params=energy.params,
                         weights="checkpoint" if trained else "random (untrained)")
        results[tracker.name] = entry
        boxes[tracker.name] = [p["box"] for p in per_frame]
        print(f"{tracker.name:14s} mean IoU {entry['mean_iou']:.3f}  success@0.5 {entry['success_at_0.5']:.2f}  "
              f"{entry['fps']:6.1f} FPS" + (f"  {entry['energy_mj']:.3f} mJ/frame (ANN {entry['ann_energy_mj']:.2f})"
                                             if meter else ""))
    video: Path | None = out / "overlay.mp4"
    try:
        write_mp4(video, _overlay_frames(clip, boxes), fps=20.0)
    except VideoError as exc:
        log.warning("no overlay video: %s", exc)
        video = None
    report = {"clip_seed": args.seed, "frames": len(clip.frames), "mode": args.mode, "trackers": results,
              "video": None if video is None else str(video),
              "note": "" if trained else "random weights track nothing in particular: --model demo (the default) "
              "is the trained model, or give a --checkpoint"}
    emit_json(report, str(out / "report.json"), False)
    print(f"wrote {out / 'report.json'}" + ("" if video is None else f" and {video}"))
    return 0


COLOURS = [(0, 0, 255), (255, 128, 0), (0, 200, 255)]  # BGR, one a tracker
TRUTH_COLOUR = (0, 255, 0)


def _overlay_frames(clip, boxes: dict[str, list]) -> Iterator[np.ndarray]:
    """The clip as BGR frames with the true box (green, thin) and each tracker's box and name; a
    tracker's first box is the true one it was initialised with, so frame 0 shows only the truth."""
    from companion.overlay_video import draw_box, draw_text

    names = list(boxes)
    colours = [COLOURS[k % len(COLOURS)] for k in range(len(names))]
    for i, frame in enumerate(clip.frames):
        bgr = cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
        draw_box(bgr, clip.boxes[i], TRUTH_COLOUR, 1)
        if i >= 1:
            for name, colour in zip(names, colours):
                draw_box(bgr, boxes[name][i - 1], colour, 2)
            draw_text(bgr, names, colours)
        yield bgr
