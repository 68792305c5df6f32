"""Camera rendering speed: frames per second of `Camera.render` at 640x480 (the issue asks >= 60),
median over a flight-like sequence of poses, with and without motion blur, and of `Camera.truth`
(the truth alone, what training annotations use), side by side.

    python benchmarks/bench_render.py [--frames 200] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from sim_bridge.camera import Camera, CameraConfig, Pose
from sim_bridge.world import World, WorldConfig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    world = World.build(WorldConfig(seed=3))
    build_s = time.perf_counter() - t0
    report = {"frame_size": [args.width, args.height], "world_build_s": build_s, "variants": {}}
    for name, blur, truth_only in (("blur", True, False), ("no_blur", False, False), ("truth", True, True)):
        cam = Camera(world, CameraConfig(width=args.width, height=args.height, motion_blur=blur))
        call = cam.truth if truth_only else cam.render
        times = []
        for i in range(args.frames):
            t = 5.0 + i / 20.0
            s = world.target.state(t)
            heading = math.atan2(s[4], s[3]) if math.hypot(s[3], s[4]) > 0.1 else 0.0
            pose = Pose(t, np.array([s[0] - 20 * math.cos(heading), s[1] - 20 * math.sin(heading), -15.0]), yaw=heading,
                        velocity_ned=np.array([s[3], s[4], 0.0]), yaw_rate=0.3)
            a = time.perf_counter()
            call(pose)
            times.append(time.perf_counter() - a)
        med = statistics.median(times)
        report["variants"][name] = {"fps": 1.0 / med, "median_ms": med * 1e3, "p99_ms": float(np.percentile(times, 99)) * 1e3}
        print(f"{name:8s} {1.0 / med:7.1f} FPS  (median {med * 1e3:.2f} ms, p99 {np.percentile(times, 99) * 1e3:.2f} ms)")
    ratio = report["variants"]["no_blur"]["fps"] / report["variants"]["blur"]["fps"]
    truth_ratio = report["variants"]["truth"]["fps"] / report["variants"]["blur"]["fps"]
    print(f"world build {build_s:.2f} s; motion blur costs x{ratio:.2f}; the truth alone is x{truth_ratio:.2f} "
          f"faster than a render")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
