"""Stochastic weight averaging in the trainer (optim.swa_*): model.pt holds the mean of the
snapshots with BatchNorm statistics recomputed for it, last.pt keeps the training weights and
the running mean, and a resumed run averages exactly as an uninterrupted one."""

import dataclasses

import pytest
import torch

from tracker.checkpoint import CheckpointError, read_checkpoint
from training.config import ConfigError, load_train_config
from training.trainer import Trainer

from test_trainer import tiny_config


def with_optim(cfg, **changes):
    return dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, **changes))


def swa_config(out, **changes):
    return with_optim(tiny_config(out, steps=6, mi="none"), **{"swa_start_step": 2, "swa_every": 2,
                                                               "swa_bn_batches": 2, **changes})


def state(path):
    return read_checkpoint(path)["state_dict"]


def test_model_file_holds_the_mean_of_the_snapshots(tmp_path):
    # the training weights at steps 2, 4 and 6, from a run without averaging resumed in three legs
    plain = tiny_config(tmp_path / "plain", steps=6, mi="none")
    snapshots = []
    for stop in (2, 4, 6):
        leg = with_optim(plain, max_steps=stop)
        Trainer(leg).fit(resume=tmp_path / "plain" / "last.pt" if stop > 2 else None)
        snapshots.append(state(tmp_path / "plain" / "last.pt"))

    Trainer(swa_config(tmp_path / "swa")).fit()
    averaged = state(tmp_path / "swa" / "model.pt")
    last = state(tmp_path / "swa" / "last.pt")
    params = [name for name, _ in Trainer(plain).model.named_parameters()]
    for name in params:
        mean = sum(s[name] for s in snapshots) / 3
        assert torch.allclose(averaged[name], mean, atol=1e-6), name
        assert torch.equal(last[name], snapshots[-1][name]), name  # last.pt keeps the training weights
    moved = [n for n in params if not torch.allclose(averaged[n], snapshots[-1][n])]
    assert moved, "the mean equals the last weights: nothing was averaged"
    bn_means = [n for n in averaged if n.endswith("running_mean")]
    assert any(not torch.allclose(averaged[n], last[n]) for n in bn_means), "BatchNorm statistics not recomputed"
    meta = read_checkpoint(tmp_path / "swa" / "model.pt")["metadata"]
    assert meta["swa"] == {"start_step": 2, "every": 2, "averaged": 3, "bn_batches": 2}


def test_resumed_run_averages_like_an_uninterrupted_one(tmp_path):
    Trainer(swa_config(tmp_path / "full")).fit()
    Trainer(swa_config(tmp_path / "split", max_steps=3)).fit()
    Trainer(swa_config(tmp_path / "split")).fit(resume=tmp_path / "split" / "last.pt")
    full, split = state(tmp_path / "full" / "model.pt"), state(tmp_path / "split" / "model.pt")
    assert full.keys() == split.keys()
    for name in full:
        assert torch.equal(full[name], split[name]), name


def test_resume_past_the_start_without_an_average_is_refused(tmp_path):
    Trainer(with_optim(tiny_config(tmp_path, steps=6, mi="none"), max_steps=3)).fit()
    with pytest.raises(CheckpointError, match="no weight average"):
        Trainer(swa_config(tmp_path)).fit(resume=tmp_path / "last.pt")


def test_a_run_stopped_before_the_start_keeps_its_last_weights(tmp_path):
    Trainer(swa_config(tmp_path, swa_start_step=10)).fit()
    model, last = state(tmp_path / "model.pt"), state(tmp_path / "last.pt")
    assert all(torch.equal(model[n], last[n]) for n in model)
    assert read_checkpoint(tmp_path / "model.pt")["metadata"]["swa"]["averaged"] == 0


@pytest.mark.parametrize("bad", ["optim.swa_start_step=-1", "optim.swa_every=0", "optim.swa_bn_batches=0"])
def test_bad_averaging_settings_are_refused(tmp_path, bad):
    path = tmp_path / "c.yaml"
    path.write_text("model: statrack_tiny\n")
    with pytest.raises(ConfigError, match="optim"):
        load_train_config(path, [bad])
