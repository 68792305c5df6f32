"""`statrack demo`: run the spiking tracker (and OpenCV MIL beside it) on a generated clip.

This is what `make run` does until the follow-target mission exists. Without a checkpoint the
network has random weights, so the point is the pipeline (crops, spiking network, decoding,
template update, energy, timing), not accuracy: the report says so.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .common import build_tracker, emit_json

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="track a generated clip with STATrack and OpenCV MIL; write report and video")
    p.add_argument("--model", default="statrack", help="named model or checkpoint (default: statrack)")
    p.add_argument("--checkpoint", help="checkpoint file")
    p.add_argument("--frames", type=int, default=60, help="clip length")
    p.add_argument("--seed", type=int, default=0, help="clip and weight seed")
    p.add_argument("--mode", choices=["integer", "spikes"], default="integer")
    p.add_argument("--baseline", default="opencv-mil", help="comparison tracker, or 'none'")
    p.add_argument("--out", default="runs/demo", help="output folder for report.json and overlay.mp4")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import torch  # here, not at import: every statrack command (sim too) imports this module

    from tracker.base import iou
    from tracker.energy import EnergyMeter
    from training.datasets.synthetic import make_clip

    torch.manual_seed(args.seed)
    clip = make_clip(args.seed, frames=max(args.frames, 2))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trackers = [build_tracker(args.model, args.checkpoint, mode=args.mode)]
    if args.baseline != "none":
        trackers.append(build_tracker(args.baseline))
    print(f"clip: seed {args.seed}, {len(clip.frames)} frames {clip.frames[0].shape[1]}x{clip.frames[0].shape[0]}")
    trained = bool(args.checkpoint) or Path(args.model).is_file()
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
    video = out / "overlay.mp4"
    _write_overlay(video, clip, boxes)
    report = {"clip_seed": args.seed, "frames": len(clip.frames), "mode": args.mode, "trackers": results,
              "video": str(video), "note": "" if trained else "random weights track nothing in particular until "
              "a trained checkpoint is given (--checkpoint)"}
    emit_json(report, str(out / "report.json"), False)
    print(f"wrote {out / 'report.json'} and {video}")
    return 0


COLOURS = [(0, 0, 255), (255, 128, 0), (0, 200, 255)]


def _write_overlay(path: Path, clip, boxes: dict[str, list]) -> None:
    h, w = clip.frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (w, h))
    if not writer.isOpened():
        log.warning("OpenCV cannot write %s; skipping the overlay video", path)
        return
    try:
        for i, frame in enumerate(clip.frames):
            bgr = cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
            x, y, bw, bh = clip.boxes[i]
            cv2.rectangle(bgr, (int(x), int(y)), (int(x + bw), int(y + bh)), (0, 255, 0), 1)
            for k, (name, track) in enumerate(boxes.items()):
                if i >= 1:
                    x, y, bw, bh = track[i - 1]
                    cv2.rectangle(bgr, (int(x), int(y)), (int(x + bw), int(y + bh)), COLOURS[k % 3], 2)
                    cv2.putText(bgr, name, (4, 14 + 14 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.4, COLOURS[k % 3], 1)
            writer.write(bgr)
    finally:
        writer.release()
