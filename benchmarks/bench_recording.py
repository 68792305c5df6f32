"""Recording cost: bytes per minute and encode time of camera frames in each image format, on
rendered follow-me frames at 640x480 / 20 fps, written through the real Recorder and read back.

    python benchmarks/bench_recording.py [--frames 100] [--json FILE]
    python benchmarks/bench_recording.py --replay FILE.mcap [--json FILE]

All variants use the same frames in one run, so the size ratios are exact and the timings
comparable; MB/min counts the whole MCAP file (frames, annotations and a 20 Hz pipeline record).

--replay measures what replaying a recording costs instead: `replay(..., "recorded")` of FILE
through the whole-file reader (`read_recording`, every frame in memory: how `statrack replay`
read until it streamed) and through the lazy one (`open_recording`, what it uses now), each in
a fresh process, side by side in one run: the peak resident memory the replay added (VmHWM
after it minus before it, the imports excluded), the process's peak, and the wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.recording import Recorder, RecordingConfig, encode_image  # noqa: E402
from companion.topics import TICK  # noqa: E402
from tracker.bench import cpu_model  # noqa: E402
from training.datasets.rendered import RenderedSequence  # noqa: E402

REPLAY = textwrap.dedent("""
    import json, sys, time
    from companion.recording_reader import read_recording
    from companion.recording_stream import open_recording
    from companion.replay import replay
    from companion.resource_sampler import peak_rss_mb
    how, path = sys.argv[1], sys.argv[2]
    before, start = peak_rss_mb(), time.monotonic()
    recording = read_recording(path) if how == "whole file" else open_recording(path)
    report = replay(recording, "recorded", progress=False, keep_rows=False).report
    print(json.dumps({"added_mb": peak_rss_mb() - before, "peak_mb": peak_rss_mb(), "wall_s": time.monotonic() - start,
                      "frames": report["frames"], "ticks": report["ticks"], "exact": report["exact"]}))
""")


def replay_memory(path: Path) -> dict:
    """Peak RSS and wall time of replaying `path` with each reader, each in its own process."""
    size = path.stat().st_size
    print(f"{cpu_model()}, {os.cpu_count()} CPUs; replay of {path} ({size / 1e6:.0f} MB)", flush=True)
    out = {"cpu": cpu_model(), "recording": str(path), "bytes": size, "readers": {}}
    for how in ("whole file", "lazy"):
        proc = subprocess.run([sys.executable, "-c", REPLAY, how, str(path)], capture_output=True, text=True,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
        if proc.returncode != 0:
            out["readers"][how] = {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
            print(f"{how:10s} failed: {out['readers'][how]['error']}", flush=True)
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        out["readers"][how] = r
        print(f"{how:10s} replay added {r['added_mb']:8.1f} MB resident (process peak {r['peak_mb']:7.1f} MB) in "
              f"{r['wall_s']:6.1f} s; {r['frames']} frames, {r['ticks']} ticks, exact {r['exact']}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--fps", type=float, default=20.0)
    parser.add_argument("--json")
    parser.add_argument("--replay", metavar="FILE", help="measure replaying this recording instead (see above)")
    args = parser.parse_args(argv)
    if args.replay:
        report = replay_memory(Path(args.replay))
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        return 0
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
