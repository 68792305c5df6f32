"""Validation while training: held-out sequences are tracked and scored at the configured steps
and at the last one, best.pt keeps the best, training is unchanged by it, and validation seeds
that the training data also generate are refused."""

import csv
import dataclasses

import numpy as np
import pytest
import torch

from tracker.config import ConfigError
from tracker.runtime import SpikingTracker
from training.config import DataConfig, DatasetSpec, LossConfig, OptimConfig, TrainConfig, ValidationConfig
from training.trainer import Trainer


def config(out, steps=5, every=2, first_seed=6000) -> TrainConfig:
    return TrainConfig(
        model="statrack_tiny",
        data=DataConfig(datasets=(DatasetSpec("synthetic", count=40, first_seed=900, frames=30),), max_gap=10,
                        samples_per_epoch=4 * steps),
        loss=LossConfig(mi="adaptive", mi_warmup_steps=2),
        optim=OptimConfig(batch_size=4, lr=1e-3, epochs=1, lr_drop_epoch=1, grad_clip=1.0),
        seed=5, output_dir=str(out), checkpoint_every=100, log_every=1,
        validation=ValidationConfig(every=every, first_seed=first_seed, count=2, frames=12),
    )


def rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_validation_scores_the_held_out_sequences_and_best_pt_is_the_best(tmp_path):
    Trainer(config(tmp_path)).fit()
    Trainer(config(tmp_path)).fit()  # a fresh run in the same folder starts a fresh table
    table = rows(tmp_path / "validation.csv")
    assert [int(r["step"]) for r in table] == [2, 4, 5]  # every 2 steps, and the last one
    aucs = [float(r["auc"]) for r in table]
    assert all(0.0 <= a <= 1.0 for a in aucs) and all(int(r["sequences"]) == 2 for r in table)
    meta = torch.load(tmp_path / "best.pt", weights_only=True)["metadata"]
    best = int(np.argmax(aucs))  # the first of equal figures: a later equal one does not replace it
    assert meta["validation"]["step"] == int(table[best]["step"]) == meta["steps"]
    assert meta["validation"]["auc"] == pytest.approx(aucs[best])
    assert meta["validation"]["data"] == "synthetic seeds 6000-6001, 12 frames"
    tracker = SpikingTracker.from_checkpoint(tmp_path / "best.pt")
    frame = np.full((96, 128, 3), 90, np.uint8)
    tracker.init(frame, (40, 30, 24, 24))
    assert tracker.update(frame).valid


def test_a_run_with_validation_trains_exactly_like_one_without(tmp_path):
    Trainer(config(tmp_path / "with", steps=4, every=1)).fit()
    Trainer(config(tmp_path / "without", steps=4, every=0)).fit()
    assert (tmp_path / "with" / "validation.csv").exists() and not (tmp_path / "without" / "validation.csv").exists()
    losses = [[r["loss"] for r in rows(tmp_path / d / "metrics.csv")] for d in ("with", "without")]
    assert losses[0] == losses[1] and len(losses[0]) == 4
    digest = [(tmp_path / d / "weights_rank0.sha256").read_text() for d in ("with", "without")]
    assert digest[0] == digest[1]
    bn = [torch.load(tmp_path / d / "model.pt", weights_only=True)["state_dict"] for d in ("with", "without")]
    stats = [k for k in bn[0] if k.endswith(("running_mean", "running_var"))]
    assert stats and all(torch.equal(bn[0][k], bn[1][k]) for k in stats)


def test_validation_that_draws_random_numbers_leaves_the_training_stream_alone(tmp_path, monkeypatch):
    # Training draws from torch's global RNG (the RPM's random orientation), so a validation that
    # drew from it too would shift every later step unless the trainer restores the state.
    import training.trainer as trainer_module

    real_validate = trainer_module.validate

    def drawing(*args, **kwargs):
        torch.rand(17)
        return real_validate(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "validate", drawing)
    Trainer(config(tmp_path / "with", steps=4, every=1)).fit()
    monkeypatch.undo()
    Trainer(config(tmp_path / "without", steps=4, every=0)).fit()
    assert len(rows(tmp_path / "with" / "validation.csv")) == 4
    losses = [[r["loss"] for r in rows(tmp_path / d / "metrics.csv")] for d in ("with", "without")]
    assert losses[0] == losses[1] and len(losses[0]) == 4
    digest = [(tmp_path / d / "weights_rank0.sha256").read_text() for d in ("with", "without")]
    assert digest[0] == digest[1]


def test_resume_keeps_the_rows_up_to_its_step_and_redoes_the_rest(tmp_path):
    full = config(tmp_path, steps=5, every=1)
    upto = lambda n: dataclasses.replace(full, optim=dataclasses.replace(full.optim, max_steps=n))  # noqa: E731
    Trainer(upto(2)).fit()
    torch.save(torch.load(tmp_path / "last.pt", weights_only=False), tmp_path / "at2.pt")
    Trainer(upto(3)).fit(resume=tmp_path / "at2.pt")
    assert [int(r["step"]) for r in rows(tmp_path / "validation.csv")] == [1, 2, 3]
    # killed after step 3 but resumed from the step-2 checkpoint: step 3 is redone, not listed twice
    Trainer(full).fit(resume=tmp_path / "at2.pt")
    table = rows(tmp_path / "validation.csv")
    assert [int(r["step"]) for r in table] == [1, 2, 3, 4, 5]
    best = torch.load(tmp_path / "best.pt", weights_only=True)["metadata"]["validation"]
    assert best["auc"] == pytest.approx(max(float(r["auc"]) for r in table))


def test_a_failing_validation_is_logged_and_the_run_still_ends_with_its_model(tmp_path, monkeypatch, caplog):
    import training.trainer as trainer_module

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(trainer_module, "validate", broken)
    final = Trainer(config(tmp_path, steps=4, every=1)).fit()
    assert final is not None and final.exists() and (tmp_path / "last.pt").exists()
    assert not (tmp_path / "validation.csv").exists() and not (tmp_path / "best.pt").exists()
    failures = [r for r in caplog.records if "validation at step 1 failed" in r.getMessage()]
    assert len(failures) == 1 and "disk full" in failures[0].getMessage()  # logged once, then off


@pytest.mark.parametrize("first_seed", [898, 940])  # 898-899 and 940-941 are beside 900-939
def test_validation_seeds_beside_the_training_seeds_are_accepted(tmp_path, first_seed):
    Trainer(config(tmp_path, first_seed=first_seed))


@pytest.mark.parametrize("first_seed", [899, 939])  # 899-900 and 939-940 touch 900-939
def test_validation_seeds_that_training_also_generates_are_refused(tmp_path, first_seed):
    with pytest.raises(ConfigError, match="overlap data.datasets.0"):
        Trainer(config(tmp_path, first_seed=first_seed))


def test_through_the_grid_best_pt_is_on_the_grid_and_scores_what_was_validated(tmp_path):
    from tracker.checkpoint import load_checkpoint
    from tracker.grid import is_on_grid
    from training.validation import validate, validation_sequences

    cfg = config(tmp_path, steps=2, every=1)
    Trainer(dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, weight_grid=True))).fit()
    model, meta = load_checkpoint(tmp_path / "best.pt")
    assert is_on_grid(model, model.config.spike_levels)
    again = validate(model, validation_sequences(cfg.validation))
    assert again.auc == pytest.approx(meta["validation"]["auc"], abs=1e-12)
