"""The trainer: loss falls on synthetic data, resume is exact, the output loads in the runtime,
and two DDP processes (gloo, CPU) end with identical weights."""

import csv
import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from tracker.checkpoint import CheckpointError
from tracker.runtime import SpikingTracker
from training.config import DataConfig, DatasetSpec, LossConfig, OptimConfig, TrainConfig
from training.trainer import Trainer, data_label


def tiny_config(out, steps=6, workers=0, mi="adaptive", lr=1e-3, batch=4) -> TrainConfig:
    return TrainConfig(
        model="statrack_tiny",
        data=DataConfig(datasets=(DatasetSpec("synthetic", count=50, first_seed=900, frames=30),), max_gap=10,
                        samples_per_epoch=batch * steps, num_workers=workers),
        loss=LossConfig(mi=mi, mi_warmup_steps=2),
        optim=OptimConfig(batch_size=batch, lr=lr, epochs=1, lr_drop_epoch=1, grad_clip=1.0),
        seed=3, output_dir=str(out), checkpoint_every=3, log_every=1,
    )


def read_metrics(path):
    with open(path) as fh:
        return [{k: float(v) if v not in ("", "nan") else float("nan") for k, v in row.items()} for row in csv.DictReader(fh)]


@pytest.mark.slow
def test_total_loss_falls_on_synthetic_sequences(tmp_path):
    # the suite's torch threads (conftest): forcing two here left every later test in this
    # process with two OpenMP threads spinning beside the other worker, and a 6-step resume test
    # that takes seconds ran for more than ten minutes
    cfg = tiny_config(tmp_path, steps=40, batch=8, lr=2e-3)
    Trainer(cfg).fit()
    losses = [row["loss"] for row in read_metrics(tmp_path / "metrics.csv")]
    assert len(losses) == 40
    assert np.mean(losses[-8:]) < 0.7 * np.mean(losses[:8])


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    full = tiny_config(tmp_path / "full", steps=6, workers=2)
    Trainer(full).fit()
    reference = read_metrics(tmp_path / "full" / "metrics.csv")

    first = tiny_config(tmp_path / "split", steps=6, workers=2)
    first = dataclasses.replace(first, optim=dataclasses.replace(first.optim, max_steps=3))
    Trainer(first).fit()
    second = tiny_config(tmp_path / "split", steps=6, workers=2)
    Trainer(second).fit(resume=tmp_path / "split" / "last.pt")
    resumed = read_metrics(tmp_path / "split" / "metrics.csv")
    assert [r["step"] for r in resumed] == [1, 2, 3, 4, 5, 6]
    for a, b in zip(reference, resumed):
        for key in ("loss", "focal", "giou", "l1", "sim", "lambda_mi", "mi_estimate"):
            assert a[key] == b[key], (a["step"], key)
    digest = lambda d: (tmp_path / d / "weights_rank0.sha256").read_text()  # noqa: E731
    assert digest("full") == digest("split")


def test_final_model_loads_in_the_runtime_with_its_provenance(tmp_path, rng):
    cfg = tiny_config(tmp_path, steps=2, mi="none")
    final = Trainer(cfg).fit()
    tracker = SpikingTracker.from_checkpoint(final)
    frame = rng.integers(0, 256, size=(120, 160, 3), dtype=np.uint8)
    tracker.init(frame, (40, 40, 30, 30))
    assert tracker.update(frame).valid
    meta = torch.load(final, weights_only=True)["metadata"]
    assert meta["steps"] == 2 and meta["seed"] == 3 and meta["train_config"]["model"] == "statrack_tiny"
    assert meta["data"] == ["synthetic:50x1.0"] and len(meta["commit"]) > 0
    with pytest.raises(CheckpointError, match="no training state"):
        Trainer(cfg).fit(resume=final)


def test_metadata_names_the_held_out_sequences():
    """Two runs on the same real root with different splits must not carry the same label."""
    base = DatasetSpec("otb", root="../sot-train", weight=1.5, exclude=("a_1", "b_2"))
    assert data_label(base) == "otb:../sot-trainx1.5 without a_1,b_2"
    other = dataclasses.replace(base, exclude=("a_1", "b_2", "c_3"))
    assert data_label(other) != data_label(base)
    chosen = DatasetSpec("otb", root="../sot-train", sequences=("c_3",))
    assert data_label(chosen).endswith(" only c_3")
    near = DatasetSpec("synthetic", count=4000, near_distractor=0.5)
    assert data_label(near) == "synthetic:4000x1.0 near 0.5"


@pytest.mark.slow
def test_two_ddp_processes_end_with_identical_weights(tmp_path):
    config = tmp_path / "ddp.yaml"
    config.write_text(
        "model: statrack_tiny\nseed: 1\nlog_every: 1\ncheckpoint_every: 100\n"
        f"output_dir: {tmp_path / 'out'}\n"
        "data:\n  datasets: [{kind: synthetic, count: 20, first_seed: 500, frames: 30}]\n"
        "  samples_per_epoch: 24\n  max_gap: 10\n"
        "loss: {mi: adaptive, mi_warmup_steps: 1}\n"
        "optim: {batch_size: 4, lr: 1.0e-3, epochs: 1, lr_drop_epoch: 1}\n")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           "-m", "companion.cli", "train", "--config", str(config)],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = tmp_path / "out"
    rank0, rank1 = (out / "weights_rank0.sha256").read_text(), (out / "weights_rank1.sha256").read_text()
    assert rank0 == rank1
    rows = read_metrics(out / "metrics.csv")
    assert len(rows) == 3  # 24 samples / (4 per rank x 2 ranks)
