"""`statrack train`: AMIM training of STATrack from a YAML config with key=value overrides."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train STATrack (AMIM) from a config",
                       description="Train STATrack with AMIM. Multi-GPU: torchrun --nproc_per_node N -m companion.cli "
                                   "train --config FILE. Overrides use dotted keys, e.g. optim.lr=1e-4 "
                                   "data.datasets.0.root=/data/got10k loss.mi=fixed.")
    p.add_argument("--config", required=True, help="training config YAML (see configs/train/)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, values parsed as YAML")
    p.add_argument("--resume", help="continue from this training checkpoint (last.pt)")
    p.add_argument("--output", help="output folder (overrides output_dir)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps (overrides optim.max_steps)")
    p.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from training.config import load_train_config
    from training.trainer import Trainer

    overrides = list(args.overrides)
    if args.output:
        overrides.append(f"output_dir={args.output}")
    if args.max_steps is not None:
        overrides.append(f"optim.max_steps={args.max_steps}")
    cfg = load_train_config(args.config, overrides)
    trainer = Trainer(cfg, device=args.device)
    if trainer.dist.main:
        print(f"training {trainer.model_config.name} for {trainer.total_steps} steps "
              f"({trainer.steps_per_epoch} per epoch, batch {cfg.optim.batch_size} x {trainer.dist.world_size}) "
              f"into {cfg.output_dir}")
    final = trainer.fit(resume=args.resume)
    if final is not None:
        # Only a plot this run drew: a resumed run's folder may hold an earlier segment's.
        print(f"wrote {final} and {trainer.output / 'last.pt'}; metrics in {trainer.output / 'metrics.csv'}"
              + (f", curves in {trainer.curves}" if trainer.curves is not None else ""))
    return 0
