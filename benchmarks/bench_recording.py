"""Recording cost: bytes per minute and encode time of camera frames in each image format, on
rendered follow-me frames at 640x480 / 20 fps, written through the real Recorder and read back.

    python benchmarks/bench_recording.py [--frames 100] [--json FILE]

All variants use the same frames in one run, so the size ratios are exact and the timings
comparable; MB/min counts the whole MCAP file (frames, annotations and a 20 Hz pipeline record).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from companion.recording import Recorder, RecordingConfig, encode_image
from companion.topics import TICK
from training.datasets.rendered import RenderedSequence


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--fps", type=float, default=20.0)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    seq = RenderedSequence(seed=11, frames=args.frames, width=640, height=480, fps=args.fps)
    frames = [seq.frame(i) for i in range(args.frames)]
    variants = {"jpeg q90": RecordingConfig(image_format="jpeg", jpeg_quality=90),
                "jpeg q75": RecordingConfig(image_format="jpeg", jpeg_quality=75),
                "jpeg q90 at 5 fps": RecordingConfig(image_format="jpeg", jpeg_quality=90, image_fps=5.0),
                "png (lossless)": RecordingConfig(image_format="png"),
                "no images": RecordingConfig(image_format="none")}
    report = {"frame_size": [640, 480], "fps": args.fps, "frames": args.frames, "variants": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, cfg in variants.items():
            path = Path(tmp) / "bench.mcap"
            encode_ms = []
            if cfg.image_format != "none":
                for image in frames[:20]:
                    t0 = time.perf_counter()
                    encode_image(image, cfg.image_format, cfg.jpeg_quality)
                    encode_ms.append((time.perf_counter() - t0) * 1e3)
            # faster than real time here: let the queue hold every frame instead of dropping
            rec = Recorder(path, {"bench": True}, dataclasses.replace(cfg, max_pending_images=len(frames) + 1))
            t0 = time.monotonic()
            for k, image in enumerate(frames):
                t = t0 + k / args.fps
                rec.frame(k, t, image)
                rec.annotations(t, (300, 200, 40, 30), (301, 201, 40, 30), (299, 200, 41, 30))
                rec.event(TICK, t, {"seq": k, "now": t, "setpoint": [1.0, 0.5, 0.0, 0.1]})
            stats = rec.close()
            minutes = args.frames / args.fps / 60.0
            report["variants"][name] = {"mb_per_min": stats["bytes"] / 1e6 / minutes,
                                        "encode_ms_median": statistics.median(encode_ms) if encode_ms else 0.0,
                                        "images": stats["images"], "dropped": stats["images_dropped"]}
    base = report["variants"]["jpeg q90"]["mb_per_min"]
    for name, v in report["variants"].items():
        v["size_vs_jpeg_q90"] = v["mb_per_min"] / base
        print(f"{name:20s} {v['mb_per_min']:8.1f} MB/min  x{v['size_vs_jpeg_q90']:.2f}  "
              f"encode {v['encode_ms_median']:5.1f} ms/frame  ({v['images']} frames stored)")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
