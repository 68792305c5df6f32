"""Training throughput on this machine: pairs per second of the data pipeline alone and of
full training steps (forward, AMIM, backward, AdamW) for a config, plus peak memory.

    python benchmarks/bench_training.py [--config configs/train/synthetic_small.yaml] [--steps 20] [--json FILE]

Both figures come from the same process, side by side, so their ratio says whether data
loading or compute bounds training.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

from training.config import load_train_config
from training.trainer import Trainer


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/train/synthetic_small.yaml")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args(argv)
    out_dir = Path("runs/bench_training")
    cfg = load_train_config(args.config, [f"output_dir={out_dir}", f"optim.max_steps={args.steps + args.warmup}",
                                          "checkpoint_every=1000000"])
    before = peak_rss_mib()
    trainer = Trainer(cfg, device="cpu")
    batch = cfg.optim.batch_size

    loader = trainer._loader(0)
    data_times, start = [], time.perf_counter()
    for i, _ in enumerate(loader):
        now = time.perf_counter()
        if i >= args.warmup:
            data_times.append(now - start)
        start = now
    data_pairs_s = batch / statistics.median(data_times)

    trainer.actor.train()
    step_times = []
    for i, sample in enumerate(trainer._loader(0)):
        t0 = time.perf_counter()
        trainer._train_step(sample)
        if i >= args.warmup:
            step_times.append(time.perf_counter() - t0)
    step_pairs_s = batch / statistics.median(step_times)
    report = {
        "config": args.config, "model": trainer.model_config.name, "batch_size": batch,
        "threads": torch.get_num_threads(), "data_workers": cfg.data.num_workers,
        "data_pipeline_pairs_per_s": data_pairs_s, "train_step_pairs_per_s": step_pairs_s,
        "data_over_compute": data_pairs_s / step_pairs_s,
        "peak_rss_mib": peak_rss_mib(), "rss_growth_mib": peak_rss_mib() - before,
        "trainable_params": sum(p.numel() for p in trainer.actor.parameters()),
    }
    print(f"{report['model']} batch {batch}: data pipeline {data_pairs_s:.1f} pairs/s "
          f"({cfg.data.num_workers} workers), training step {step_pairs_s:.1f} pairs/s "
          f"(compute only; data is {report['data_over_compute']:.1f}x faster), peak RSS {report['peak_rss_mib']:.0f} MiB")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
